"""Is a robot description usable?  Size, numbers and physics of a URDF, checked before and
after Pinocchio reads it.

What is refused, always with the file and the link or joint it concerns:

* **Size** (before parsing, then before building; :mod:`arm_sqp.limits`): file bytes, number
  of ``<link>`` elements, number of moving joints after locking.
* **Numbers** Pinocchio's parser (urdfdom) would complain about: a non-numeric or non-finite
  value in ``<mass>``, ``<inertia>``, an ``<origin>``, ``<axis>`` or ``<limit>``.  urdfdom only
  prints such complaints and then drops the element (an ``<inertial>`` vanishes and the arm is
  solved lighter); :func:`check_parser_output` turns any complaint it prints into an error, so
  nothing urdfdom rejects is used silently.
* **Physics of each link** (what makes the joint-space inertia B positive definite): mass
  ``m >= 0``; the rotational inertia about the centre of mass positive semi-definite, with
  principal moments obeying the triangle inequalities ``I1 + I2 >= I3`` (a rigid body's
  moments are integrals of ``y^2 + z^2`` etc., so each is at most the sum of the other two);
  ``m = 0`` only with zero inertia (a frame-only link).  Tolerance: ``1e-6`` of the trace,
  since exporters round to about six digits (thin rods sit on the equality exactly).
* **Joints**: a zero axis, a negative effort or velocity limit, ``lower > upper``.
* **B itself** (:func:`check_mass_matrix`): with every link physical, B can still be singular
  when a joint moves nothing (a subtree without mass or rotor inertia about its axis); B is
  factorised at three configurations and the joint that moves no inertia is named.

``effort="0"`` / ``velocity="0"``: URDF makes both attributes mandatory and exporters write 0
when no limit is known, so 0 means *no bound*, as ``lower == upper`` does for positions
(example-robot-data's double pendulums write 0 everywhere).  It is never silent:
:func:`zero_limits` lists such joints, the arm records them in ``Arm.unlimited`` and loading
warns (:class:`arm_sqp.errors.ModelWarning`).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..limits import SizeLimits, format_bytes, how_to_raise

MOVING = ("revolute", "prismatic", "continuous")
_REL_TOL = 1e-6


def check_file_size(path: Path, limits: SizeLimits) -> None:
    """Refuse a file above ``limits.urdf_bytes`` before reading it."""
    size = path.stat().st_size
    if size > limits.urdf_bytes:
        raise ModelError(
            f"URDF {path} is {format_bytes(size)}; the limit is "
            f"{format_bytes(limits.urdf_bytes)} ({how_to_raise('urdf_bytes')})"
        )


def check_counts(root: ET.Element, path: Path, locked: set[str], limits: SizeLimits) -> None:
    """Refuse more links, or more moving joints (after locking), than the limits allow."""
    links = sum(1 for _ in root.iter("link"))
    if links > limits.links:
        raise ModelError(
            f"URDF {path} has {links:,} links; the limit is {limits.links:,} "
            f"({how_to_raise('links')})"
        )
    moving = [
        j.get("name") for j in root.iter("joint") if j.get("type") in MOVING
    ]  # fmt: skip
    dof = sum(1 for name in moving if name not in locked)
    if dof > limits.dof:
        raise ModelError(
            f"URDF {path} has {dof} moving joints (after locking); the limit is {limits.dof} "
            f"(lock joints with locked_joints=[...] / --lock, or {how_to_raise('dof')})"
        )


def _numbers(elem: ET.Element, attr: str, count: int, where: str) -> np.ndarray | None:
    """The ``count`` finite numbers of ``elem.attr`` (``None`` when absent)."""
    text = elem.get(attr)
    if text is None:
        return None
    parts = text.split()
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        kind = "a finite number" if count == 1 else f"{count} finite numbers"
        raise ModelError(f"{where}: <{elem.tag}> has {attr}={text!r}, which is not {kind}")
    return np.array(values)


def _check_origin(parent: ET.Element, where: str) -> None:
    origin = parent.find("origin")
    if origin is not None:
        _numbers(origin, "xyz", 3, where)
        _numbers(origin, "rpy", 3, where)


def check_link(link: ET.Element, path: Path) -> None:
    """Numbers and physics of one link's ``<inertial>`` (see the module docstring)."""
    where = f"URDF {path}: link {link.get('name', '?')!r}"
    inertial = link.find("inertial")
    if inertial is None:
        return
    _check_origin(inertial, where)
    mass_el = inertial.find("mass")
    mass = 0.0 if mass_el is None else _numbers(mass_el, "value", 1, where)
    mass = 0.0 if mass is None else float(np.asarray(mass).ravel()[0])
    inertia_el = inertial.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    vals = dict.fromkeys(keys, 0.0)
    if inertia_el is not None:
        for key in keys:
            v = _numbers(inertia_el, key, 1, where)
            vals[key] = 0.0 if v is None else float(v[0])
    if mass < 0:
        raise ModelError(f"{where}: mass {mass:g} kg is negative")
    inertia = np.array(
        [
            [vals["ixx"], vals["ixy"], vals["ixz"]],
            [vals["ixy"], vals["iyy"], vals["iyz"]],
            [vals["ixz"], vals["iyz"], vals["izz"]],
        ]
    )
    moments = np.linalg.eigvalsh(inertia)
    tol = _REL_TOL * max(float(np.abs(moments).sum()), 1e-300)
    shown = ", ".join(f"{k}={vals[k]:g}" for k in keys)
    if mass == 0 and np.any(np.abs(moments) > 0):
        raise ModelError(
            f"{where}: mass 0 with a non-zero inertia ({shown}); a massless link must have "
            "zero inertia (or give it its mass)"
        )
    if moments[0] < -tol:
        raise ModelError(
            f"{where}: the inertia ({shown}) is not positive semi-definite (principal moments "
            f"{', '.join(f'{m:.4g}' for m in moments)} kg m^2)"
        )
    if moments[0] + moments[1] < moments[2] - tol:
        raise ModelError(
            f"{where}: the inertia ({shown}) violates the triangle inequality of a rigid body: "
            f"principal moments {moments[0]:.4g} + {moments[1]:.4g} < {moments[2]:.4g} kg m^2"
        )


def check_joint(joint: ET.Element, path: Path) -> None:
    """Numbers of one joint's origin, axis and limits; a zero axis; crossed limits."""
    where = f"URDF {path}: joint {joint.get('name', '?')!r}"
    _check_origin(joint, where)
    axis_el = joint.find("axis")
    if axis_el is not None and joint.get("type") in MOVING:
        axis = _numbers(axis_el, "xyz", 3, where)
        if axis is not None and not np.linalg.norm(axis) > 0:
            raise ModelError(f"{where}: <axis xyz={axis_el.get('xyz')!r}> has zero length")
    limit = joint.find("limit")
    if limit is None:
        return
    values = {}
    for attr in ("lower", "upper", "effort", "velocity"):
        v = _numbers(limit, attr, 1, where)
        if v is not None:
            values[attr] = float(v[0])
    for attr in ("effort", "velocity"):
        if values.get(attr, 0.0) < 0:
            raise ModelError(f"{where}: <limit {attr}={limit.get(attr)!r}> is negative")
    if "lower" in values and "upper" in values and values["lower"] > values["upper"]:
        raise ModelError(f"{where}: <limit lower {values['lower']:g} > upper {values['upper']:g}>")


def check_tree(root: ET.Element, path: Path) -> None:
    """:func:`check_link` on every link, :func:`check_joint` on every joint."""
    for link in root.iter("link"):
        check_link(link, path)
    for joint in root.iter("joint"):
        check_joint(joint, path)


def zero_limits(root: ET.Element) -> dict[str, tuple[str, ...]]:
    """Moving joints whose ``<limit>`` writes ``effort="0"`` or ``velocity="0"``."""
    out = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") not in MOVING or limit is None:
            continue
        zeros = tuple(a for a in ("effort", "velocity") if limit.get(a) is not None
                      and float(limit.get(a)) == 0.0)  # fmt: skip
        if zeros:
            out[joint.get("name", "?")] = zeros
    return out


_ERROR = re.compile(r"^\s*Error:\s*(.*)$")


def parser_errors(text: str) -> list[str]:
    """urdfdom's ``Error:`` lines in captured stderr, without the source-location lines."""
    return [m.group(1).strip() for line in text.splitlines() if (m := _ERROR.match(line))]


def check_parser_output(text: str, path: Path) -> None:
    """Refuse a description urdfdom complained about, even when it went on and built a model
    (it drops the element it could not read)."""
    errors = parser_errors(text)
    if errors:
        raise ModelError(f"URDF {path}: urdfdom could not read it: {'; '.join(errors)}")


def check_mass_matrix(model, path: Path | str) -> None:
    """Refuse a model whose joint-space inertia B is singular, naming the joint that moves no
    inertia and the links it carries.  B is factorised at the neutral configuration and two
    fixed pseudo-random ones inside the position limits."""
    import pinocchio as pin

    data = model.createData()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    lo = np.where(np.isfinite(lo) & (np.abs(lo) < 1e9), lo, -np.pi)
    hi = np.where(np.isfinite(hi) & (np.abs(hi) < 1e9), hi, np.pi)
    rng = np.random.default_rng(20260915)
    configs = [np.clip(pin.neutral(model), lo, hi)] + [rng.uniform(lo, hi) for _ in range(2)]
    for q in configs:
        B = pin.crba(model, data, q)
        B = np.triu(B) + np.triu(B, 1).T
        w, V = np.linalg.eigh(B)
        scale = max(float(np.abs(np.diag(B)).max()), 1e-300)
        if w[0] > 1e-12 * scale:
            continue
        jid = int(np.argmax(np.abs(V[:, 0]))) + 1  # joint ids start at 1 (0 is the universe)
        carried = [
            f.name for f in model.frames
            if f.type == pin.BODY and f.parentJoint in set(model.subtrees[jid])
        ]  # fmt: skip
        raise ModelError(
            f"URDF {path}: joint {model.names[jid]!r} moves no inertia, so B is singular "
            f"(smallest eigenvalue {w[0]:.3g}): the links it carries ({', '.join(carried)}) "
            "have no mass or inertia about its axis and it has no armature"
        )
