"""The URDF of an :class:`~arm_sqp.model.arm.Arm` loaded into MuJoCo, as the same arm.

MuJoCo (the ``mujoco`` package, the ``sim`` extra) parses the URDF itself: link inertias,
joint axes and origins, position limits (``jnt_range``, enforced as MuJoCo's soft limit
constraints), effort limits (``jnt_actfrcrange``, clamping the joint motors), ``<dynamics
damping friction>``.  What it does not read, or reads differently from arm_sqp, is set here:

* the text is the one Pinocchio reads (:func:`~arm_sqp.model.urdf_load.prepare_urdf`), with
  ``<visual>``, ``<collision>`` and ``<mujoco>`` removed: the plant has no contacts, and mesh
  paths (``package://``) mean nothing to MuJoCo;
* locked joints (the Panda's fingers) become fixed joints, their reference position folded into
  the joint origin, as Pinocchio's ``buildReducedModel`` does;
* ``fusestatic`` is off, so every link stays a body (the end-effector link carries a payload);
* armature: MuJoCo ignores arm_sqp's ``<armature>`` elements (``dof_armature`` stays 0), so
  ``dof_armature`` is the Arm's ``armature`` per joint;
* gravity is Pinocchio's (``model.gravity``), not MuJoCo's default;
* one motor (gear 1) per joint, so ``ctrl`` is the joint torque [Nm] (force [N]);
* damping and dry friction are given by the caller (the URDF's values plus the plant's
  disturbances); dry friction (``dof_frictionloss``) is stiffened, see :data:`FRICTION_SOLIMP`.

:func:`mujoco_model` then compares MuJoCo's mass matrix and bias forces with Pinocchio's at a
few random states and refuses a model that differs (nothing dropped silently).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import DependencyError, ModelError
from .arm import Arm
from .urdf_load import prepare_urdf

MUJOCO_EXTRA = "pip install 'arm-sqp[sim]' (or pip install mujoco)"
FRICTION_TIMECONST_STEPS = 2.0
"""Time constant of dry-friction rows (``dof_solref``, damping ratio 1) in MuJoCo steps: twice
the step, the smallest MuJoCo recommends, instead of its default 0.02 s."""
FRICTION_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
"""Impedance of dry-friction rows.  With MuJoCo's defaults (solref 0.02 s, solimp 0.9-0.95) a
joint held by stiction creeps: 7e-3 rad/s on the two-link arm loaded 50 Nm below its 100 Nm
friction; with these, 1.3e-6 rad/s (docs/simulation.md)."""
CHECK_TOLERANCE = 1e-9
"""Largest relative difference of MuJoCo's mass matrix and bias forces from Pinocchio's."""


def import_mujoco():
    """The ``mujoco`` module, or DependencyError saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise DependencyError(
            f"the MuJoCo plant needs the mujoco package, which is not installed: {MUJOCO_EXTRA}"
        ) from None
    return mujoco


@dataclass(frozen=True)
class MuJoCoArm:
    """A compiled MuJoCo model of an Arm.

    Attributes
    ----------
    model : mujoco.MjModel
    qpos, dof : int arrays (nq,)
        Where the Arm's joints (in its order) are in ``qpos`` and ``qvel``; actuator ``i``
        drives the Arm's joint ``i``.
    """

    model: object
    qpos: np.ndarray
    dof: np.ndarray


def mujoco_urdf(arm: Arm) -> str:
    """The URDF text MuJoCo gets for ``arm`` (see the module docstring)."""
    text, _, _ = prepare_urdf(arm.urdf_path, arm.locked_joints)
    root = ET.fromstring(text)
    for element in root.findall("mujoco"):
        root.remove(element)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    if arm.locked_joints:
        full = pin.buildModelFromXML(text)
        for joint in root.iter("joint"):
            name = joint.get("name")
            if name in arm.locked_joints:
                jid = full.getJointId(name)
                value = float(arm.reference_configuration[full.joints[jid].idx_q])
                _fix_joint(joint, value)
    return ET.tostring(root, encoding="unicode")


def _fix_joint(joint: ET.Element, value: float) -> None:
    """Make ``joint`` fixed at position ``value`` (its motion folded into its origin)."""

    def numbers(element, key: str, default: str) -> np.ndarray:
        text = default if element is None else element.get(key, default)
        return np.array(text.split(), dtype=float)

    origin = joint.find("origin")
    xyz, rpy = numbers(origin, "xyz", "0 0 0"), numbers(origin, "rpy", "0 0 0")
    axis = numbers(joint.find("axis"), "xyz", "1 0 0")
    axis = axis / np.linalg.norm(axis)
    if joint.get("type") == "prismatic":
        motion = pin.SE3(np.eye(3), axis * value)
    else:
        motion = pin.SE3(pin.exp3(axis * value), np.zeros(3))
    placed = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz) * motion
    for tag in ("axis", "limit", "dynamics", "mimic", "origin", "safety_controller"):
        for element in joint.findall(tag):
            joint.remove(element)
    joint.set("type", "fixed")
    ET.SubElement(
        joint,
        "origin",
        xyz=" ".join(repr(float(v)) for v in placed.translation),
        rpy=" ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(placed.rotation)),
    )


def mujoco_model(
    arm: Arm,
    *,
    viscous: np.ndarray,
    coulomb: np.ndarray,
    timestep: float = 0.002,
    integrator: str = "euler",
    payload_mass: float = 0.0,
    payload_offset=(0.0, 0.0, 0.0),
    reference: Arm | None = None,
) -> MuJoCoArm:
    """MuJoCo's model of ``arm``.

    Parameters
    ----------
    arm : Arm
    viscous, coulomb : arrays (nv,)
        Joint damping [Nm s/rad] and dry friction [Nm] (``dof_damping``,
        ``dof_frictionloss``), in the Arm's joint order.
    timestep : float
        MuJoCo's step [s].
    integrator : {"euler", "implicitfast", "implicit", "rk4"}
    payload_mass, payload_offset : float [kg], 3 floats [m]
        A point mass in the end-effector frame: a body welded to the body of the joint that
        carries the frame.
    reference : Arm, optional
        The Pinocchio model MuJoCo's is checked against (default ``arm``; with a payload, the
        arm with it).

    Raises ModelError when MuJoCo cannot compile the URDF or its dynamics differ from
    Pinocchio's, DependencyError without MuJoCo.
    """
    mujoco = import_mujoco()
    try:
        spec = mujoco.MjSpec.from_string(mujoco_urdf(arm))
        spec.compiler.fusestatic = False
        for name in arm.joint_names:
            motor = spec.add_actuator(name=f"{name}_motor", target=name)
            motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
        if payload_mass > 0:
            frame = arm.model.frames[arm.ee_frame_id]
            carrier = spec.joint(arm.model.names[frame.parentJoint]).parent
            body = carrier.add_body(name="arm_sqp_payload")
            body.pos = frame.placement.act(np.asarray(payload_offset, float))
            body.explicitinertial = True
            body.mass, body.ipos, body.iquat = payload_mass, [0, 0, 0], [1, 0, 0, 0]
            body.inertia = [0.0, 0.0, 0.0]  # a point mass
        model = spec.compile()
    except ValueError as exc:  # MuJoCo's compiler errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"MuJoCo cannot load URDF {arm.urdf_path}: {first}") from None
    names = tuple(model.joint(i).name for i in range(model.njnt))
    if names != arm.joint_names:
        raise ModelError(
            f"MuJoCo reads the joints of {arm.urdf_path} as {names}, arm_sqp as {arm.joint_names}"
        )
    qpos = np.array([model.jnt_qposadr[i] for i in range(model.njnt)])
    dof = np.array([model.jnt_dofadr[i] for i in range(model.njnt)])
    model.opt.gravity[:] = arm.model.gravity.linear
    model.opt.timestep = timestep
    model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    model.dof_armature[dof] = arm.armature
    out = MuJoCoArm(model, qpos, dof)
    check_dynamics(out, reference or arm)
    model.dof_damping[dof] = viscous
    model.dof_frictionloss[dof] = coulomb
    model.dof_solref[dof] = FRICTION_TIMECONST_STEPS * timestep, 1.0
    model.dof_solimp[dof] = FRICTION_SOLIMP
    return out


def check_dynamics(mj: MuJoCoArm, arm: Arm, samples: int = 3) -> float:
    """The largest relative difference between MuJoCo's and Pinocchio's mass matrix and bias
    forces (Coriolis and gravity) at ``samples`` random states (fixed seed); ModelError above
    :data:`CHECK_TOLERANCE`.  Call it before setting damping or friction."""
    mujoco = import_mujoco()
    data = mujoco.MjData(mj.model)
    rng = np.random.default_rng(0)
    lo = np.clip(arm.position_lower, -np.pi, np.pi)
    hi = np.clip(arm.position_upper, -np.pi, np.pi)
    worst = 0.0
    M = np.zeros((mj.model.nv, mj.model.nv))
    for _ in range(samples):
        q, v = rng.uniform(lo, hi), rng.uniform(-1.0, 1.0, arm.nv)
        data.qpos[mj.qpos], data.qvel[mj.dof] = q, v
        mujoco.mj_forward(mj.model, data)
        mujoco.mj_fullM(mj.model, data, M)
        M_pin = arm.mass_matrix(q)
        bias_pin = pin.rnea(arm.model, arm.data, q, v, np.zeros(arm.nv))
        for ours, theirs in (
            (M[np.ix_(mj.dof, mj.dof)], M_pin),
            (data.qfrc_bias[mj.dof], bias_pin),
        ):
            scale = max(1.0, float(np.max(np.abs(theirs))))
            worst = max(worst, float(np.max(np.abs(ours - theirs))) / scale)
    if worst > CHECK_TOLERANCE:
        raise ModelError(
            f"MuJoCo loads {arm.urdf_path} with other dynamics than Pinocchio (relative "
            f"difference {worst:.2e} in the mass matrix or bias forces): an element one of "
            "them does not read, such as an inertia MuJoCo refuses"
        )
    return worst
