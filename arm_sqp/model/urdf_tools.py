"""Editing robot descriptions with yourdfpy (e.g. a mismatched model for robustness tests)."""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from ..errors import InputError, ModelError
from .urdf_load import prepare_urdf


def scale_inertia(
    path: str | os.PathLike,
    factor: float,
    out: str | os.PathLike | None = None,
    *,
    links: Iterable[str] | None = None,
    scale_armature: bool = True,
    locked: Iterable[str] = (),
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
    locked : joints the model locks (mimic finger joints may be among them), as
        ``Arm.from_urdf(locked_joints=)``; the file is checked as that call checks it.

    Returns
    -------
    Path of the written URDF.
    """
    if not (np.isfinite(factor) and factor > 0):
        raise InputError(f"inertia scale factor must be positive, got {factor}")
    chosen = None if links is None else set(links)

    def scale(name: str) -> float:
        return factor if chosen is None or name in chosen else 1.0

    armature_factor = factor if scale_armature else 1.0
    return _rewrite(path, out, scale, scale, armature_factor, chosen, f"x{factor:g}", locked)


def scale_inertials(
    path: str | os.PathLike,
    *,
    mass: Mapping[str, float] | None = None,
    inertia: Mapping[str, float] | None = None,
    out: str | os.PathLike | None = None,
    locked: Iterable[str] = (),
) -> Path:
    """Write a copy of a URDF with each link's mass and rotational inertia scaled separately.

    Parameters
    ----------
    path : URDF to read.
    mass : link name -> positive factor of its mass (missing links keep theirs).
    inertia : link name -> positive factor of its inertia tensor (about its centre of mass).
    out : where to write; default a new temporary file.
    locked : joints the model locks, as for :func:`scale_inertia`.

    The ``<armature>`` elements are written back unchanged (``Arm.from_urdf(..., armature=)``
    overrides them).  Scaling the mass alone keeps the centre of mass and the tensor, so the
    spatial inertia stays physically valid for every positive factor.

    Returns
    -------
    Path of the written URDF.
    """
    mass, inertia = dict(mass or {}), dict(inertia or {})
    for label, table in (("mass", mass), ("inertia", inertia)):
        for name, value in table.items():
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{label} scale of link {name!r} must be positive, got {value}")
    named = set(mass) | set(inertia)
    return _rewrite(
        path,
        out,
        lambda n: mass.get(n, 1.0),
        lambda n: inertia.get(n, 1.0),
        1.0,
        named,
        "scaled",
        locked,
    )


def _rewrite(path, out, mass_of, inertia_of, armature_factor, links, tag, locked=()) -> Path:
    """The URDF at ``path`` with link ``n``'s mass times ``mass_of(n)`` and its inertia times
    ``inertia_of(n)``, armature times ``armature_factor``; written to ``out`` (or a temp file).
    ``locked`` joints may be mimic joints (checked as ``Arm.from_urdf`` checks them)."""
    import yourdfpy

    src = Path(path)
    _, armature, _ = prepare_urdf(src, locked)  # validates the file and reads <armature>
    try:
        urdf = yourdfpy.URDF.load(str(src), build_scene_graph=False, load_meshes=False)
    except Exception as exc:  # yourdfpy raises various errors on bad files
        raise ModelError(f"yourdfpy cannot read {src}: {exc}") from None
    chosen = None if links is None else set(links)
    known = {link.name for link in urdf.robot.links}
    if chosen is not None and not chosen <= known:
        raise ModelError(f"unknown links {sorted(chosen - known)}; links are {sorted(known)}")
    for link in urdf.robot.links:
        if link.inertial is None:
            continue
        link.inertial.mass = float(link.inertial.mass) * mass_of(link.name)
        link.inertial.inertia = np.asarray(link.inertial.inertia) * inertia_of(link.name)
    text = urdf.write_xml_string()
    root = ET.fromstring(text)
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in armature:
            ET.SubElement(joint, "armature", value=repr(armature[name] * armature_factor))
    if out is None:
        fd, out = tempfile.mkstemp(suffix=".urdf", prefix=f"{src.stem}_{tag}_")
        os.close(fd)
    out = Path(out)
    ET.ElementTree(root).write(out, encoding="unicode", xml_declaration=True)
    return out
