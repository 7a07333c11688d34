"""`Arm`: any fixed-base URDF arm through Pinocchio (CRBA, RNEA, ABA and their derivatives).

Armature (reflected rotor inertia, added to the diagonal of B) is read from the URDF itself:
URDF has no tag for it, so arm_sqp reads an ``<armature value="..."/>`` child of each
``<joint>`` (other parsers ignore it); ``Arm.from_urdf(..., armature=...)`` overrides it.

Supported joints are 1-DoF (revolute, prismatic).  Continuous joints are loaded as revolute
joints with unbounded angle (the angle is not wrapped, so a goal of ``2 pi`` is not ``0``);
position limits with ``lower == upper`` (CAD exporters write ``0 0`` when none is set) count as
unbounded too, and so do ``effort="0"`` / ``velocity="0"`` (with a :class:`ModelWarning`).
Every description is read by :mod:`arm_sqp.model.urdf_load`, checked by
:mod:`arm_sqp.model.urdf_check` (sizes, numbers, physics, B positive
definite) and refused with the file and the element when it fails.
Floating and planar joints are refused; mimic joints and extra joints (grippers) must be
locked with ``locked_joints=[...]`` at a reference configuration.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import ModelError
from . import urdf_check
from .base import ArmModel, as_vector
from .kinematics import frame_table, pinocchio_frame_terms
from .urdf_load import UNBOUNDED, load_model

PACKAGED_URDF = Path(__file__).parent.parent / "data" / "two_link.urdf"
"""The report's two-link arm, shipped inside the package."""

_POOL = 128  # pin.Data objects kept for batched derivative evaluations
_EE_NAMES = ("ee", "end_effector", "ee_link", "tool0", "tool", "flange", "tcp")


class Arm(ArmModel):
    """A fixed-base arm loaded from a URDF into Pinocchio.

    Use :meth:`from_urdf` (or :func:`arm_sqp.model.robots.load_robot` for example-robot-data).

    Attributes
    ----------
    model, data : pin.Model, pin.Data
        Pinocchio model (after locking joints) and its workspace.
    urdf_path : Path
        The description it came from.
    package_dirs : list of str
        Where ``package://`` mesh paths are resolved (used by the viewer).
    locked_joints : tuple of str
        Joints removed by locking them at ``reference_configuration`` (full-model q).
    ee_frame : str
        Name of the end-effector frame.
    unlimited : dict joint -> tuple of "effort" / "velocity"
        Joints without an effort or velocity bound (URDF ``0`` or no ``<limit>``; see
        :mod:`arm_sqp.model.urdf_check`).
    compiled_frames : bool
        Frame Jacobians of a list of frames come from generated C (:mod:`arm_sqp.dynamics.frames`,
        built on the first Jacobian call for that list); set when the arm's dynamics compile
        (:func:`~arm_sqp.dynamics.kernels.make_step_kernel`).  Otherwise Pinocchio, unless a kernel
        was registered by :func:`arm_sqp.dynamics.frames.frame_kernel`.  Same results to 1e-12.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        urdf_path: Path,
        package_dirs: Sequence[str] = (),
        locked_joints: Sequence[str] = (),
        reference_configuration: np.ndarray | None = None,
        end_effector: str | None = None,
        name: str | None = None,
    ) -> None:
        if model.nq != model.nv:
            kinds = sorted({j.shortname() for j in model.joints[1:] if j.nq != j.nv})
            raise ModelError(
                f"model {model.name!r} has joints with nq != nv ({', '.join(kinds)}); only "
                "1-DoF revolute/prismatic joints are supported"
            )
        if model.nq == 0:
            raise ModelError(f"model {model.name!r} has no moving joint")
        self.model = model
        self.data = model.createData()
        self.urdf_path = Path(urdf_path)
        self.package_dirs = list(package_dirs)
        self.locked_joints = tuple(locked_joints)
        self.reference_configuration = (
            np.zeros(0) if reference_configuration is None else np.asarray(reference_configuration)
        )
        self.name = name or model.name
        self.nq = model.nq
        self.joint_names = tuple(model.names[1:])
        lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
        # lower == upper (exporters write 0/0 when no limit is set) means "no limit"
        unset = lo == hi
        lo[(lo <= -UNBOUNDED) | unset] = -np.inf
        hi[(hi >= UNBOUNDED) | unset] = np.inf
        self.position_lower, self.position_upper = lo, hi
        vel, eff = model.velocityLimit.copy(), model.effortLimit.copy()
        vel[vel <= 0] = np.inf  # URDF 0 = not given (see arm_sqp.model.urdf_check)
        eff[eff <= 0] = np.inf
        self.velocity_limit, self.effort_limit = vel, eff
        self.unlimited = {
            name: kinds
            for name, e, v in zip(self.joint_names, eff, vel, strict=True)
            if (kinds := tuple(k for k, x in (("effort", e), ("velocity", v)) if x == np.inf))
        }
        urdf_check.check_mass_matrix(model, self.urdf_path)
        self.frame_names, self._frame_pin_ids = frame_table(model)
        self.ee_frame = end_effector or self._default_end_effector()
        if self.ee_frame not in self.frame_names:
            names = list(self.frame_names)
            raise ModelError(f"no frame named {self.ee_frame!r} in {self.name}; frames: {names}")
        self.ee_frame_id = self._frame_pin_ids[self.frame_names.index(self.ee_frame)]
        # compiled kernels of lists of frames (arm_sqp.dynamics.frames.frame_kernel registers them)
        self._frame_kernels: dict[tuple[int, ...], object] = {}
        self.compiled_frames = False

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike | None = None,
        *,
        armature: Mapping[str, float] | Sequence[float] | None = None,
        locked_joints: Iterable[str] = (),
        reference_configuration: Mapping[str, float] | Sequence[float] | None = None,
        end_effector: str | None = None,
        package_dirs: Sequence[str] = (),
        name: str | None = None,
    ) -> Arm:
        """Load a fixed-base arm.

        Parameters
        ----------
        path : path or None
            URDF file; ``None`` is the packaged two-link arm of the report.
        armature : dict joint -> kg m^2, or one value per (unlocked) joint, optional
            Reflected rotor inertias; by default the ``<armature>`` elements of the URDF.
        locked_joints : names
            Joints to remove (grippers, mimic joints), held at ``reference_configuration``.
        reference_configuration : dict joint -> value, or full-model q, optional
            Where locked joints are held; default the neutral configuration clipped into limits.
        end_effector : str, optional
            Frame name; default a frame named like ``ee``/``tool0`` or the last link.
        package_dirs : list of str
            Folders to resolve ``package://`` URIs of meshes.
        """
        urdf_path = PACKAGED_URDF if path is None else Path(path)
        locked = list(dict.fromkeys(locked_joints))
        model, q_ref = load_model(
            urdf_path,
            armature=armature,
            locked=locked,
            reference_configuration=reference_configuration,
        )
        return cls(
            model,
            urdf_path=urdf_path,
            package_dirs=package_dirs,
            locked_joints=locked,
            reference_configuration=q_ref,
            end_effector=end_effector,
            name=name,
        )

    def _default_end_effector(self) -> str:
        frames = self.model.frames
        for candidate in _EE_NAMES:
            for frame in frames:
                if frame.name == candidate:
                    return candidate
        last = self.model.njoints - 1
        bodies = [f.name for f in frames if f.parentJoint == last and f.type == pin.BODY]
        return bodies[-1] if bodies else frames[-1].name

    def with_model(self, model: pin.Model, name: str) -> Arm:
        """This arm (URDF, locked joints, end effector) on another Pinocchio model of the same
        joints, such as a copy with edited inertias; named ``name``."""
        return Arm(
            model,
            urdf_path=self.urdf_path,
            package_dirs=self.package_dirs,
            locked_joints=self.locked_joints,
            reference_configuration=self.reference_configuration,
            end_effector=self.ee_frame,
            name=name,
        )

    @property
    def armature(self) -> np.ndarray:
        """Reflected rotor inertia per joint [kg m^2] (added to the diagonal of B)."""
        return self.model.armature.copy()

    # -- joint-space terms -----------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        q = as_vector(q, self.nq, "q")
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q, v) -> np.ndarray:
        q = as_vector(q, self.nq, "q")
        v = as_vector(v, self.nv, "v")
        return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()

    def gravity(self, q) -> np.ndarray:
        q = as_vector(q, self.nq, "q")
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def gravity_derivative(self, q) -> np.ndarray:
        q = as_vector(q, self.nq, "q")
        return pin.computeGeneralizedGravityDerivatives(self.model, self.data, q).copy()

    def _inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        # one RNEA pass (Pinocchio adds armature * a, the armature on B's diagonal): 1 us
        # against 70 us for the three terms above from Python
        return pin.rnea(self.model, self.data, q, v, a).copy()

    # -- frame kinematics (public methods in ArmModel) ---------------------------------------
    def _frame_terms(self, Q: np.ndarray, ids: tuple[int, ...], order: int, V=None) -> tuple:
        kernel = self._frame_kernels.get(ids)
        if kernel is None and order and self.compiled_frames:
            from ..dynamics.frames import make_frame_kernel  # registers it, or Pinocchio

            names = [self.frame_names[i] for i in ids]
            kernel = self._frame_kernels[ids] = make_frame_kernel(self, names)
        if kernel is not None:  # generated C of these frames (dynamics.frames)
            return kernel.evaluate(Q, order, V)
        return self._pinocchio_frame_terms(Q, ids, order, V)

    def _pinocchio_frame_terms(self, Q: np.ndarray, ids: tuple[int, ...], order: int, V=None):
        fids = [self._frame_pin_ids[i] for i in ids]
        return pinocchio_frame_terms(self.model, self.data, fids, Q, order, V)

    def _skeleton(self, q: np.ndarray) -> list[np.ndarray]:
        pin.forwardKinematics(self.model, self.data, q)
        points = [self.data.oMi[j].translation.copy() for j in range(self.model.njoints)]
        tip = pin.updateFramePlacement(self.model, self.data, self.ee_frame_id)
        return [*points, tip.translation.copy()]

    def _energy(self, q: np.ndarray, v: np.ndarray) -> float:
        kinetic = pin.computeKineticEnergy(self.model, self.data, q, v)
        kinetic += 0.5 * float(v @ (self.model.armature * v))
        return float(kinetic + pin.computePotentialEnergy(self.model, self.data, q))

    # -- batched state derivative ----------------------------------------------------------
    def _f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        n, nq = x.shape[0], self.nq
        f = np.empty((n, 2 * nq))
        f[:, :nq] = x[:, nq:]
        model, data, aba = self.model, self.data, pin.aba
        for k in range(n):
            f[k, nq:] = aba(model, data, x[k, :nq], x[k, nq:], u[k])
        return f

    def _f_jac(self, x: np.ndarray, u: np.ndarray):
        # One pin.Data per row (a pool of at most _POOL): computeABADerivatives returns views
        # into its Data, so with one Data per row the results need no copy inside the Python
        # loop and are gathered by one np.array call -- a third faster than copying per row.
        n, nq = x.shape[0], self.nq
        f = np.empty((n, 2 * nq))
        A = np.zeros((n, 2 * nq, 2 * nq))
        B = np.zeros((n, 2 * nq, nq))
        f[:, :nq] = x[:, nq:]
        A[:, :nq, nq:] = np.eye(nq)
        model, derivs = self.model, pin.computeABADerivatives
        Q, V = x[:, :nq], x[:, nq:]
        for lo in range(0, n, _POOL):
            hi = min(n, lo + _POOL)
            pool = self._data_pool(hi - lo)
            rows = zip(pool, Q[lo:hi], V[lo:hi], u[lo:hi], strict=False)
            J = np.array([derivs(model, d, q, v, t) for d, q, v, t in rows])
            f[lo:hi, nq:] = [d.ddq for d in pool[: hi - lo]]
            A[lo:hi, nq:, :nq] = J[:, 0]
            A[lo:hi, nq:, nq:] = J[:, 1]
            B[lo:hi, nq:, :] = J[:, 2]
        return f, A, B

    def _data_pool(self, size: int) -> list:
        pool = self.__dict__.setdefault("_pool", [])
        while len(pool) < size:
            pool.append(self.model.createData())
        return pool

    def __getstate__(self) -> dict:
        # compiled frame kernels (ctypes) stay in their process
        return {**self.__dict__, "_frame_kernels": {}}

    def __repr__(self) -> str:
        return f"Arm({self.name!r}, nq={self.nq}, ee={self.ee_frame!r})"
