"""PlantOptions: which simulator plays the true arm of a closed loop, and the disturbances
only the plant has (a payload, joint friction); :func:`make_plant` builds that plant.

The controller never sees these options: a payload or friction here is model error that the
controller has to live with (or an estimator has to find).  The options are plain frozen data,
a field of :class:`~arm_sqp.mpc.config.ClosedLoopConfig` (``config.plant``), so a sweep varies
them by name (``plant.payload_mass``, ``plant.coulomb_friction``, ``plant.kind``).
See ``docs/simulation.md`` for the models and the reasons behind them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from ..errors import InputError
from ..model.base import as_float_array, as_scalar

if TYPE_CHECKING:
    from ..model.base import ArmModel
    from .config import ClosedLoopConfig
    from .plant import Plant

PLANT_KINDS = ("own", "mujoco")
"""``own``: arm_sqp's RK4 of the Pinocchio model (:class:`~arm_sqp.mpc.plant.Plant`);
``mujoco``: MuJoCo's own integrator on the same URDF
(:class:`~arm_sqp.mpc.plant_mujoco.MuJoCoPlant`)."""
MUJOCO_INTEGRATORS = ("euler", "implicitfast", "implicit", "rk4")
"""MuJoCo's integrators (``mjINT_EULER`` ... ``mjINT_RK4``); ``euler`` is MuJoCo's default
(semi-implicit Euler with implicit joint damping)."""
MUJOCO_DEFAULT_TIMESTEP = 0.002
"""MuJoCo's default ``opt.timestep`` [s] (the plant takes ``ceil(h / timestep)`` equal steps
per controller interval ``h``)."""


def _friction(value, name: str) -> float | tuple[float, ...]:
    arr = as_float_array(value, name)
    if arr.ndim > 1 or arr.size == 0:
        raise InputError(f"{name} must be one number or one per joint, got {value!r:.80}")
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0)):
        raise InputError(f"{name} must be finite and >= 0, got {arr.tolist()}")
    return float(arr) if arr.ndim == 0 else tuple(float(v) for v in arr)


@dataclass(frozen=True)
class PlantOptions:
    """The simulated arm of a closed loop and its plant-only disturbances.

    Attributes
    ----------
    kind : {"own", "mujoco"}
        ``own`` (default): arm_sqp's plant, RK4 of the Pinocchio model
        (``ClosedLoopConfig.plant_substeps`` steps per interval, ``plant_method``);
        ``mujoco``: MuJoCo on the same URDF (the ``sim`` extra, ``pip install arm-sqp[sim]``).
    timestep : float or None
        MuJoCo's step [s]; None: MuJoCo's default 0.002 s.  The plant takes
        ``ceil(h / timestep)`` equal steps per controller interval ``h``, so the step used is
        at most this (``own`` plants refuse it: their step is ``plant_substeps``).
    integrator : {"euler", "implicitfast", "implicit", "rk4"}
        MuJoCo's integrator (default ``euler``, MuJoCo's default).
    payload_mass : float
        A point mass [kg] fixed to the end-effector frame (default 0: none).
    payload_offset : tuple of 3 floats
        Where the payload sits, in the end-effector frame [m] (default its origin).
    viscous_friction : float or tuple
        Joint viscous friction [Nm s/rad, N s/m], one value for every joint or one per joint
        (default 0).
    coulomb_friction : float or tuple
        Joint Coulomb (dry) friction [Nm, N], one value or one per joint (default 0).  Exact
        (set-valued, with stiction) in both plants.
    urdf_dynamics : bool or None
        Whether the URDF's ``<dynamics damping friction>`` are added to the two frictions.
        None (default): as each simulator reads the URDF by itself, yes for MuJoCo (its
        parser reads them), no for the own plant (Pinocchio's dynamics, the controller's too,
        ignore them: the nominal scenario stays an exact model).
    """

    kind: Literal["own", "mujoco"] = "own"
    timestep: float | None = None
    integrator: Literal["euler", "implicitfast", "implicit", "rk4"] = "euler"
    payload_mass: float = 0.0
    payload_offset: tuple = (0.0, 0.0, 0.0)
    viscous_friction: float | tuple = 0.0
    coulomb_friction: float | tuple = 0.0
    urdf_dynamics: bool | None = None

    def __post_init__(self) -> None:
        setv = object.__setattr__
        for name, value, choices in (
            ("plant kind", self.kind, PLANT_KINDS),
            ("MuJoCo integrator", self.integrator, MUJOCO_INTEGRATORS),
        ):
            if not isinstance(value, str) or value not in choices:
                raise InputError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")
        if self.kind == "mujoco":  # missing MuJoCo stops a run (or a sweep) before it starts
            from ..model.mujoco_model import import_mujoco

            import_mujoco()
        if self.timestep is not None:
            step = as_scalar(self.timestep, "plant timestep [s]")
            if not step > 0:
                raise InputError(f"plant timestep must be positive [s], got {step:g}")
            if self.kind != "mujoco":
                raise InputError(
                    "plant timestep is MuJoCo's step; the own plant's step is set by "
                    "plant_substeps (RK4 steps per controller interval)"
                )
            setv(self, "timestep", step)
        if self.kind != "mujoco" and self.integrator != "euler":
            raise InputError(
                f"integrator {self.integrator!r} is MuJoCo's; the own plant integrates with "
                "RK4 (plant_substeps) or adaptively (plant_method)"
            )
        mass = as_scalar(self.payload_mass, "payload mass [kg]")
        if mass < 0:
            raise InputError(f"payload mass must be >= 0 [kg], got {mass:g}")
        setv(self, "payload_mass", mass)
        offset = as_float_array(self.payload_offset, "payload offset [m]")
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise InputError(
                f"payload offset must be 3 finite numbers [m] (x, y, z in the end-effector "
                f"frame), got {self.payload_offset!r:.80}"
            )
        setv(self, "payload_offset", tuple(float(v) for v in offset))
        setv(self, "viscous_friction", _friction(self.viscous_friction, "viscous friction"))
        setv(self, "coulomb_friction", _friction(self.coulomb_friction, "Coulomb friction"))
        if self.urdf_dynamics not in (None, True, False):
            raise InputError(
                f"urdf_dynamics must be true, false or none, got {self.urdf_dynamics!r}"
            )

    @property
    def has_payload(self) -> bool:
        return self.payload_mass > 0

    @property
    def with_urdf_dynamics(self) -> bool:
        """Whether this plant has the URDF's ``<dynamics>`` (``urdf_dynamics`` resolved)."""
        return self.kind == "mujoco" if self.urdf_dynamics is None else bool(self.urdf_dynamics)

    def friction(self, model: ArmModel) -> tuple[np.ndarray, np.ndarray]:
        """``(viscous, coulomb)`` per joint of ``model``: these options, plus the URDF's
        ``<dynamics damping friction>`` (Pinocchio's ``model.damping``, ``model.friction``;
        zero for a closed-form model) when :attr:`with_urdf_dynamics`."""
        pin_model = getattr(model, "model", None) if self.with_urdf_dynamics else None
        out = []
        for name, value, urdf in (
            ("viscous friction", self.viscous_friction, "damping"),
            ("Coulomb friction", self.coulomb_friction, "friction"),
        ):
            arr = np.broadcast_to(np.asarray(value, float), np.shape(value) or (model.nv,))
            if arr.shape != (model.nv,):
                raise InputError(
                    f"{name} has {arr.size} values but {model.name} has {model.nv} joints "
                    f"({', '.join(model.joint_names)}): give one value or one per joint"
                )
            base = np.zeros(model.nv) if pin_model is None else np.asarray(getattr(pin_model, urdf))
            out.append(arr + base)
        return out[0], out[1]

    def describe(self) -> str:
        """One line: which plant, and its disturbances."""
        if self.kind == "mujoco":
            step = self.timestep or MUJOCO_DEFAULT_TIMESTEP
            text = f"MuJoCo ({self.integrator}, step <= {1e3 * step:g} ms)"
        else:
            text = "own (Pinocchio, RK4)"
        extra = []
        if self.has_payload:
            extra.append(f"payload {self.payload_mass:g} kg at {self.payload_offset} m")
        for name, value in (
            ("viscous", self.viscous_friction),
            ("Coulomb", self.coulomb_friction),
        ):
            if np.any(np.asarray(value) > 0):
                extra.append(f"{name} friction {value}")
        return text + (" + " + ", ".join(extra) if extra else "")


def make_plant(config: ClosedLoopConfig, model: ArmModel, x0, noise_std: float = 0.0) -> Plant:
    """The plant of ``config.plant`` for the arm ``model`` at ``x0``: inputs held for
    ``config.h``, measurement noise ``noise_std``, seed ``config.seed``.

    Raises InputError for a disturbance the model cannot take (a payload or MuJoCo on a
    closed-form model) and DependencyError when MuJoCo is asked for and not installed.
    """
    from .plant import Plant
    from .plant_disturbances import with_payload

    opts = config.plant
    common = dict(dt=config.h, noise_std=noise_std, seed=config.seed)
    if opts.kind == "mujoco":
        from .plant_mujoco import MuJoCoPlant

        return MuJoCoPlant(model, x0, options=opts, **common)
    viscous, coulomb = opts.friction(model)
    if opts.has_payload:
        model = with_payload(model, opts.payload_mass, opts.payload_offset)
    return Plant(
        model,
        x0,
        substeps=config.plant_substeps,
        method=config.plant_method,
        viscous=viscous,
        coulomb=coulomb,
        **common,
    )
