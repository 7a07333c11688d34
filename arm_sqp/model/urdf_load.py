"""Reading a URDF into a Pinocchio model for :class:`arm_sqp.model.arm.Arm`.

The file is checked by :mod:`arm_sqp.model.urdf_check` and rewritten for Pinocchio
(continuous joints as unbounded revolute ones, the ``<mimic>`` of locked joints removed, the
``<armature>`` elements read); what urdfdom prints on stderr is captured into the error; locked
joints are removed at the reference configuration and the armature is set.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError, ModelWarning
from ..limits import current_limits
from . import urdf_check
from .base import as_vector

UNBOUNDED = 1e9
"""``|position limit|`` at or beyond this [rad or m] counts as "no limit"."""


@contextlib.contextmanager
def _captured_stderr():
    """Capture what C++ code (urdfdom) prints on file descriptor 2, to put it in our error."""
    buf: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            saved = os.dup(2)
        except OSError:  # no usable fd 2: nothing to capture
            yield buf
            return
        os.dup2(tmp.fileno(), 2)
        try:
            yield buf
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            buf.append(tmp.read().decode(errors="replace"))


def _first_error_line(text: str) -> str:
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("Error:"):
            return line[len("Error:") :].strip()
    return text.strip().splitlines()[0] if text.strip() else ""


def prepare_urdf(
    path: Path, locked: Iterable[str] = ()
) -> tuple[str, dict[str, float], dict[str, tuple[str, ...]]]:
    """Read ``path``; return URDF text ready for Pinocchio, the armature per joint name and
    the joints whose ``<limit>`` writes ``effort="0"`` / ``velocity="0"``.

    Raises ModelError for a missing, oversized or malformed file, a description that fails
    :mod:`arm_sqp.model.urdf_check`, a floating/planar joint or a mimic joint that is not in
    ``locked``.  A locked mimic joint loses its ``<mimic>`` element (it is
    then an ordinary joint, removed when locked).  Continuous joints are rewritten as revolute
    joints with unbounded limits.
    """
    locked = set(locked)
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}")
    limits = current_limits()
    urdf_check.check_file_size(path, limits)
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise ModelError(f"malformed URDF {path}: {exc}") from None
    root = tree.getroot()
    if root.tag != "robot":
        raise ModelError(f"malformed URDF {path}: root element is <{root.tag}>, not <robot>")
    urdf_check.check_counts(root, path, locked, limits)
    urdf_check.check_tree(root, path)
    zeros = urdf_check.zero_limits(root)
    armature: dict[str, float] = {}
    for joint in root.iter("joint"):
        name, jtype = joint.get("name", "?"), joint.get("type", "?")
        if jtype in ("floating", "planar"):
            raise ModelError(
                f"URDF {path} has a {jtype} joint '{name}': arm_sqp handles fixed-base arms "
                "with 1-DoF joints only"
            )
        mimic = joint.find("mimic")
        if mimic is not None and name in locked:
            joint.remove(mimic)
        elif mimic is not None:
            raise ModelError(
                f"URDF {path}: joint '{name}' is a mimic joint; lock it with "
                f"locked_joints=['{name}'] (command line: --lock {name}); Pinocchio's dynamics "
                "derivatives refuse mimic joints"
            )
        if jtype == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="0", velocity="0")
            limit.set("lower", f"{-10 * UNBOUNDED:g}")
            limit.set("upper", f"{10 * UNBOUNDED:g}")
        arm = joint.find("armature")
        if arm is not None:
            try:
                armature[name] = float(arm.get("value", "nan"))
            except ValueError:
                armature[name] = float("nan")
            if not np.isfinite(armature[name]) or armature[name] < 0:
                raise ModelError(
                    f"URDF {path}: joint '{name}' has armature value={arm.get('value')!r}; it "
                    "must be a non-negative number [kg m^2]"
                )
    return ET.tostring(root, encoding="unicode"), armature, zeros


def load_model(
    urdf_path: Path,
    *,
    armature: Mapping[str, float] | Sequence[float] | None = None,
    locked: Iterable[str] = (),
    reference_configuration: Mapping[str, float] | Sequence[float] | None = None,
) -> tuple[pin.Model, np.ndarray]:
    """The Pinocchio model of ``urdf_path`` (joints ``locked`` removed) and the full-model
    reference configuration they are held at.

    Parameters as :meth:`arm_sqp.model.arm.Arm.from_urdf`.  Raises ModelError for a file that
    fails :func:`prepare_urdf` or Pinocchio's parser, unknown locked joints or armature names;
    warns (ModelWarning) about zero effort/velocity limits, read as "not given".
    """
    locked = list(dict.fromkeys(locked))
    text, urdf_armature, zeros = prepare_urdf(urdf_path, locked)
    with _captured_stderr() as err:
        try:
            full = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as exc:
            full = exc
    if isinstance(full, Exception):
        detail = _first_error_line(err[0] if err else "") or str(full)
        raise ModelError(f"malformed URDF {urdf_path}: {detail}") from None
    # urdfdom prints what it could not read and drops it: never use such a model
    urdf_check.check_parser_output(err[0] if err else "", urdf_path)
    names = list(full.names[1:])
    arm_full = np.zeros(full.nv)
    for jname, value in urdf_armature.items():
        if jname in names:
            jid = full.getJointId(jname)
            arm_full[full.joints[jid].idx_v] = value
    full.armature = arm_full

    unknown = [j for j in locked if j not in names]
    if unknown:
        raise ModelError(f"cannot lock {unknown}: joints of {full.name} are {names}")
    q_ref = _reference(full, reference_configuration)
    model = full
    if locked:
        ids = [full.getJointId(j) for j in locked]
        model = pin.buildReducedModel(full, ids, q_ref)
    if armature is not None:
        model.armature = _armature_vector(model, armature)
    zeros = {j: z for j, z in zeros.items() if j not in locked}
    if zeros:
        listed = "; ".join(f"{j}: {'=0, '.join(z)}=0" for j, z in zeros.items())
        kinds = sorted({k for z in zeros.values() for k in z})
        warnings.warn(
            f"URDF {urdf_path}: {listed} -- read as 'not given': no "
            f"{' and no '.join(f'{k} bound' for k in kinds)} in the OCP (give the limit "
            "in the URDF, or bounds u_lower/u_upper, x_lower/x_upper to the OCP)",
            ModelWarning,
            stacklevel=3,
        )
    return model, q_ref


def _reference(full: pin.Model, ref) -> np.ndarray:
    q = pin.neutral(full)
    lo, hi = full.lowerPositionLimit, full.upperPositionLimit
    q = np.clip(q, lo, hi)
    if ref is None:
        return q
    if isinstance(ref, Mapping):
        for jname, value in ref.items():
            if not full.existJointName(jname):
                raise ModelError(f"reference_configuration names unknown joint {jname!r}")
            q[full.joints[full.getJointId(jname)].idx_q] = float(value)
        return q
    return as_vector(ref, full.nq, "reference_configuration")


def _armature_vector(model: pin.Model, armature) -> np.ndarray:
    if isinstance(armature, Mapping):
        out = model.armature.copy()
        for jname, value in armature.items():
            if not model.existJointName(jname):
                raise ModelError(f"armature names unknown joint {jname!r}")
            out[model.joints[model.getJointId(jname)].idx_v] = float(value)
    else:
        out = as_vector(armature, model.nv, "armature")
    if np.any(out < 0) or not np.all(np.isfinite(out)):
        raise InputError(f"armature must be finite and non-negative, got {out.tolist()}")
    return out
