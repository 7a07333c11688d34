"""MuJoCoPlant: the closed loop's true arm simulated by MuJoCo instead of arm_sqp's own RK4.

The same URDF as the controller's :class:`~arm_sqp.model.arm.Arm`, loaded by MuJoCo
(:func:`arm_sqp.model.mujoco_model.mujoco_model`), integrated by MuJoCo's own integrator
(default its semi-implicit Euler) at its own step (default 2 ms, ``ceil(h / timestep)`` equal
steps per controller interval ``h``): an independent check of everything the own plant
shares with the controller (Pinocchio, our integrators).  Inputs, noise and the recorded path
work as in :class:`~arm_sqp.mpc.plant.Plant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.arm import Arm
from ..model.base import ArmModel
from ..model.mujoco_model import import_mujoco, mujoco_model
from .plant import Plant
from .plant_disturbances import with_payload
from .plant_options import MUJOCO_DEFAULT_TIMESTEP, PlantOptions


@dataclass
class MuJoCoPlant(Plant):
    """A simulated arm in MuJoCo (fields as :class:`~arm_sqp.mpc.plant.Plant`; ``substeps``
    and ``method`` are not used).

    Parameters
    ----------
    options : PlantOptions
        MuJoCo's step and integrator, the payload and the joint friction.

    Attributes
    ----------
    steps : int
        MuJoCo steps per input (``ceil(dt / timestep)``), of ``dt / steps`` [s] each.
    mujoco : MuJoCoArm
        The compiled model and the joints' addresses in it.
    """

    options: PlantOptions = field(default_factory=lambda: PlantOptions(kind="mujoco"))

    def __post_init__(self) -> None:
        if not isinstance(self.options, PlantOptions):
            raise InputError(f"options must be PlantOptions, got {type(self.options).__name__}")
        if not isinstance(self.model, Arm):
            raise InputError(
                f"the MuJoCo plant loads a URDF; {self.model.name} is "
                f"{type(self.model).__name__}: load the arm from a URDF or a robot name"
            )
        self._mj = import_mujoco()
        super().__post_init__()
        opts = self.options
        requested = opts.timestep or MUJOCO_DEFAULT_TIMESTEP
        self.steps = max(1, math.ceil(self.dt / requested - 1e-9))
        viscous, coulomb = opts.friction(self.model)
        reference = self.model
        if opts.has_payload:
            reference = with_payload(self.model, opts.payload_mass, opts.payload_offset)
        self.mujoco = mujoco_model(
            self.model,
            viscous=viscous,
            coulomb=coulomb,
            timestep=self.dt / self.steps,
            integrator=opts.integrator,
            payload_mass=opts.payload_mass,
            payload_offset=opts.payload_offset,
            reference=reference,
        )
        self._data = self._mj.MjData(self.mujoco.model)
        self._rigid_body_model = reference
        self.reset()

    @property
    def rigid_body_model(self) -> ArmModel:
        """The Pinocchio model of MuJoCo's arm with its payload (friction aside)."""
        return self._rigid_body_model

    @property
    def timestep(self) -> float:
        """MuJoCo's step [s]."""
        return float(self.mujoco.model.opt.timestep)

    def reset(self) -> None:
        """Back to ``x0`` (MuJoCo's data reset too) with the noise generator re-seeded."""
        super().reset()
        data = getattr(self, "_data", None)
        if data is None:  # Plant.__post_init__ resets before the MuJoCo model exists
            return
        self._mj.mj_resetData(self.mujoco.model, data)
        nq = self.model.nq
        data.qpos[self.mujoco.qpos] = self.x0[:nq]
        data.qvel[self.mujoco.dof] = self.x0[nq:]

    def _advance(self, u: np.ndarray, dt: float | None = None) -> np.ndarray:
        model, data, step = self.mujoco.model, self._data, self._mj.mj_step
        data.ctrl[:] = u[0]
        steps, timestep = self.steps, self.dt / self.steps
        if dt is not None and dt != self.dt:  # a piece of a delayed sample: steps that fit it
            steps = max(1, math.ceil(dt / timestep - 1e-9))
            model.opt.timestep = dt / steps
        try:
            for _ in range(steps):
                step(model, data)
        finally:
            model.opt.timestep = timestep
        return np.concatenate([data.qpos[self.mujoco.qpos], data.qvel[self.mujoco.dof]])
