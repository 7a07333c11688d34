"""Editing robot descriptions with yourdfpy (e.g. a mismatched model for robustness tests)."""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .arm import _prepare_urdf
from .errors import InputError, ModelError


def scale_inertia(
    path: str | os.PathLike,
    factor: float,
    out: str | os.PathLike | None = None,
    *,
    links: Iterable[str] | None = None,
    scale_armature: bool = True,
) -> Path:
    """Write a copy of a URDF whose link masses and inertias are multiplied by ``factor``.

    This is the generic form of the report's parametric mismatch: for the packaged two-link
    arm, ``factor = 0.9`` turns b1 = 200.01 and b2 = 50 into 180.0 and 45 (the report's
    b1 = 180, b2 = 45), and scales the other parameters by 0.9 as well.  Kinematics, limits and
    visuals are untouched.  ``<armature>`` elements, which yourdfpy does not keep, are written
    back (scaled too when ``scale_armature``).

    Parameters
    ----------
    path : URDF to read.
    factor : positive scale of mass and inertia.
    out : where to write; default a new temporary file.
    links : names of the links to scale (default all).
    scale_armature : scale the reflected rotor inertias as well.

    Returns
    -------
    Path of the written URDF.
    """
    import yourdfpy

    if not (np.isfinite(factor) and factor > 0):
        raise InputError(f"inertia scale factor must be positive, got {factor}")
    src = Path(path)
    _, armature, _ = _prepare_urdf(src)  # validates the file and reads <armature>
    try:
        urdf = yourdfpy.URDF.load(str(src), build_scene_graph=False, load_meshes=False)
    except Exception as exc:  # yourdfpy raises various errors on bad files
        raise ModelError(f"yourdfpy cannot read {src}: {exc}") from None
    chosen = None if links is None else set(links)
    known = {link.name for link in urdf.robot.links}
    if chosen is not None and not chosen <= known:
        raise ModelError(f"unknown links {sorted(chosen - known)}; links are {sorted(known)}")
    for link in urdf.robot.links:
        if link.inertial is None or (chosen is not None and link.name not in chosen):
            continue
        link.inertial.mass = float(link.inertial.mass) * factor
        link.inertial.inertia = np.asarray(link.inertial.inertia) * factor
    text = urdf.write_xml_string()
    root = ET.fromstring(text)
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in armature:
            value = armature[name] * (factor if scale_armature else 1.0)
            ET.SubElement(joint, "armature", value=repr(value))
    if out is None:
        fd, out = tempfile.mkstemp(suffix=".urdf", prefix=f"{src.stem}_x{factor:g}_")
        os.close(fd)
    out = Path(out)
    ET.ElementTree(root).write(out, encoding="unicode", xml_declaration=True)
    return out
