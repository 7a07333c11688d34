"""ClosedLoopConfig: the settings of a closed-loop run as plain frozen data (the report's
Table III by default), and the choices its fields take."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..dynamics.kernels import DYNAMICS
from ..errors import InputError
from ..estimation.options import EstimatorOptions
from ..model.base import ArmModel, as_count, as_float_array, as_scalar
from ..model.lagrangian import LagrangianArm
from ..ocp.rest_task import default_rest_task
from .goal_error import GOAL_ERRORS
from .plant_options import PlantOptions
from .rti import RTIOptions, sample_multiple

SCENARIOS = ("nominal", "mismatch", "noise", "mismatch+noise")
APPLY_MODES = ("plan", "hold")
"""``plan``: the plan's first m inputs, each for h; ``hold``: the first input for m h."""
STOP_ON = ("true", "measured")
"""Which state's distance to the goal stops the loop."""
CONVERGE_RULES = ("first", "stay")
"""``first``: first sample within tol; ``stay``: within tol for ``stay_time`` seconds."""


DEFAULT_MISMATCH = {"b1": 180.0, "b2": 45.0}
"""The report's mismatched controller model (closed-form arm): b1 = 180, b2 = 45."""
DEFAULT_MISMATCH_SCALE = 0.9
"""Inertia scale of the mismatched controller model of a URDF arm."""


def closed_form_parameters() -> tuple[str, ...]:
    """The parameters of :class:`~arm_sqp.LagrangianArm` that ``mismatch`` may set."""
    return tuple(f.name for f in fields(LagrangianArm) if f.type in ("float", float))


def _choice(value, choices: tuple, name: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Settings of a closed-loop run (the report's Table III by default); plain frozen data.

    Attributes
    ----------
    scenario : str
        One of :data:`SCENARIOS`.
    x0, x_goal : tuple of float or None
        Start and goal state ``[q, dq]`` [rad, rad/s]; ``None`` (default): the arm's default
        rest task, filled in by :meth:`for_model` when the loop runs (the report's x0 and goal
        on the report's arm, :func:`~arm_sqp.ocp.rest_task.default_rest_task`).
    max_samples : int
        Samples at most (the report's 150).
    tol : float
        Convergence tolerance on ``||x - x_goal||`` (the report's 1e-3).
    stop_on : {"true", "measured"}
        Whose error stops the loop: the true plant state's or the measurement's.
    converge : {"first", "stay"}
        ``first``: converged at the first sample within ``tol``; ``stay``: the error must stay
        within ``tol`` for ``stay_time`` (the loop runs on that long, and the convergence time
        is the first sample of the stretch).
    stay_time : float
        [s] for ``converge="stay"`` (default 1 s = 10 samples).
    h : float
        Controller interval [s] (Table III's integration step 0.05 s).
    sample_time : float
        Sampling time [s], a positive integer multiple ``m`` of ``h`` (Table III's 0.1 s).
    N : int
        Controller horizon [intervals] (60: 3 s at h = 0.05 s).
    substeps : int
        RK4 steps per controller interval (1).
    apply : {"plan", "hold"}
        ``plan``: the plan's first ``m`` inputs, each held for ``h``; ``hold``: the first input
        held for the whole sample.
    plant_substeps : int
        RK4 steps of the plant per controller interval (10, i.e. 20 per 0.1 s sample).
    plant_method : {"rk4", "adaptive"}
        Fixed-step RK4 or scipy's DOP853 (rtol 1e-10).
    plant : PlantOptions
        Which simulator is the true arm (own or MuJoCo) and its plant-only disturbances
        (payload, joint friction); default the own plant without any
        (:mod:`arm_sqp.mpc.plant_options`).
    noise_std : float
        Measurement noise standard deviation of the noise scenarios (1e-3).
    seed : int
        Noise seed (an integer >= 0).
    Q, R, P : float
        Weights of OCP (16).
    mismatch : dict
        Closed-form parameters of the mismatched controller model (a
        :class:`~arm_sqp.LagrangianArm` plant only; default :data:`DEFAULT_MISMATCH`).
    mismatch_scale : float
        Inertia scale of the mismatched URDF controller model (an :class:`~arm_sqp.Arm`
        plant only; default 0.9).
    max_fallbacks : int
        Stop with status ``controller_failed`` after this many consecutive fallback samples
        (the controller has no usable plan any more).
    rti : RTIOptions
    estimator : EstimatorOptions
        The state estimator, disturbance model, measurement model and computation delay
        (:class:`~arm_sqp.estimation.options.EstimatorOptions`; default none of them: the
        controller sees the measured state, as in the report).
    dynamics : "compiled" or "interpreted", the controller OCP's ``dynamics``
    goal_error : {"state", "end-effector"}
        What ``tol`` bounds (:data:`GOAL_ERRORS`): the state's distance to ``x_goal``, or
        the end effector's distance to its position at ``x_goal`` (a rest goal) with its
        speed (for an end-effector target, whose goal state is one of many rest poses with
        the frame there).
    """

    scenario: str = "nominal"
    x0: tuple | None = None
    x_goal: tuple | None = None
    max_samples: int = 150
    tol: float = 1e-3
    stop_on: str = "true"
    converge: str = "stay"
    stay_time: float = 1.0
    h: float = 0.05
    sample_time: float = 0.1
    N: int = 60
    substeps: int = 1
    apply: str = "plan"
    plant_substeps: int = 10
    plant_method: str = "rk4"
    plant: PlantOptions = field(default_factory=PlantOptions)
    noise_std: float = 1e-3
    seed: int = 0
    Q: float = 10.0
    R: float = 0.1
    P: float = 1e8
    mismatch: dict = field(default_factory=lambda: dict(DEFAULT_MISMATCH))
    mismatch_scale: float = DEFAULT_MISMATCH_SCALE
    max_fallbacks: int = 10
    rti: RTIOptions = field(default_factory=RTIOptions)
    estimator: EstimatorOptions = field(default_factory=EstimatorOptions)
    dynamics: str = "compiled"
    goal_error: str = "state"

    def __post_init__(self) -> None:
        setv = object.__setattr__
        _choice(self.scenario, SCENARIOS, "scenario")
        _choice(self.goal_error, GOAL_ERRORS, "goal_error")
        _choice(self.apply, APPLY_MODES, "apply mode")
        _choice(self.stop_on, STOP_ON, "stop_on")
        _choice(self.converge, CONVERGE_RULES, "converge rule")
        for key in ("x0", "x_goal"):
            if getattr(self, key) is None:
                continue
            arr = as_float_array(getattr(self, key), key)
            if arr.ndim != 1 or arr.size < 2 or not np.all(np.isfinite(arr)):
                raise InputError(
                    f"{key} must be a finite state vector [q, dq], got {getattr(self, key)!r:.80}"
                )
            if arr.size % 2:
                raise InputError(
                    f"{key} has {arr.size} entries: a state [q, dq] has an even number"
                )
            setv(self, key, tuple(float(v) for v in arr))
        if self.x0 is not None and self.x_goal is not None and len(self.x0) != len(self.x_goal):
            raise InputError(
                f"x0 has {len(self.x0)} entries but x_goal has {len(self.x_goal)}: both are "
                "states [q, dq] of the same arm"
            )
        for name in ("max_samples", "N", "substeps", "plant_substeps", "max_fallbacks"):
            setv(self, name, as_count(getattr(self, name), name))
        setv(self, "seed", as_count(self.seed, "seed (of the measurement noise)", minimum=0))
        floats = ("tol", "stay_time", "h", "sample_time", "noise_std", "Q", "R", "P")
        for key in (*floats, "mismatch_scale"):
            setv(self, key, as_scalar(getattr(self, key), key, finite=False))
        _choice(self.dynamics, DYNAMICS, "dynamics")
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise InputError(f"tol must be positive, got {self.tol}")
        if not (np.isfinite(self.stay_time) and self.stay_time >= 0):
            raise InputError(f"stay_time must be a non-negative time [s], got {self.stay_time}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise InputError(f"noise_std must be a non-negative number, got {self.noise_std}")
        if not (np.isfinite(self.mismatch_scale) and self.mismatch_scale > 0):
            raise InputError(f"mismatch_scale must be positive, got {self.mismatch_scale}")
        _choice(self.plant_method, ("rk4", "adaptive"), "plant_method")
        if not isinstance(self.mismatch, dict):
            raise InputError(f"mismatch must be a dict of parameters, got {self.mismatch!r:.80}")
        known = closed_form_parameters()
        for key, value in self.mismatch.items():
            if key not in known:
                raise InputError(
                    f"unknown mismatch parameter {key!r}; mismatch sets parameters of the "
                    f"closed-form arm (LagrangianArm): {', '.join(known)}"
                )
            number = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
            if not (number and np.isfinite(value)):
                raise InputError(f"mismatch {key} must be a finite number, got {value!r:.80}")
        m = sample_multiple(self.h, self.sample_time)
        if m > self.N:
            raise InputError(
                f"sampling time {self.sample_time:g} s spans {m} intervals of h = {self.h:g} s, "
                f"more than the horizon N = {self.N}"
            )
        if not isinstance(self.rti, RTIOptions):
            raise InputError(f"rti must be RTIOptions, got {type(self.rti).__name__}")
        if not isinstance(self.plant, PlantOptions):
            raise InputError(f"plant must be PlantOptions, got {type(self.plant).__name__}")
        if not isinstance(self.estimator, EstimatorOptions):
            raise InputError(
                f"estimator must be EstimatorOptions, got {type(self.estimator).__name__}"
            )

    @classmethod
    def for_model(cls, model: ArmModel, **settings) -> ClosedLoopConfig:
        """The configuration of ``settings`` for ``model``: a start or goal not given is the
        arm's default rest task (:func:`~arm_sqp.ocp.rest_task.default_rest_task`)."""
        return cls(**settings).resolved(model)

    def resolved(self, model: ArmModel) -> ClosedLoopConfig:
        """This configuration with ``x0``/``x_goal`` filled in for ``model`` where they are
        ``None``, and both checked against the model's state size."""
        x0, x_goal = self.x0, self.x_goal
        if x0 is None or x_goal is None:
            d0, dg = default_rest_task(model)
            x0 = tuple(float(v) for v in d0) if x0 is None else x0
            x_goal = tuple(float(v) for v in dg) if x_goal is None else x_goal
        for key, value in (("x0", x0), ("x_goal", x_goal)):
            if len(value) != model.nx:
                raise InputError(
                    f"{key} has {len(value)} entries but the state [q, dq] of {model.name} has "
                    f"{model.nx} (joints {', '.join(model.joint_names)}); leave {key} out "
                    "for the arm's default rest task"
                )
        if (x0, x_goal) == (self.x0, self.x_goal):
            return self
        return replace(self, x0=x0, x_goal=x_goal)

    @property
    def m(self) -> int:
        """Controller intervals per sample, ``sample_time / h``."""
        return sample_multiple(self.h, self.sample_time)

    @property
    def has_mismatch(self) -> bool:
        return "mismatch" in self.scenario

    @property
    def has_noise(self) -> bool:
        return "noise" in self.scenario

    @property
    def stay_samples(self) -> int:
        """Samples after the first one within ``tol`` that must stay within it (0: first)."""
        if self.converge == "first":
            return 0
        return int(np.ceil(self.stay_time / self.sample_time - 1e-9))
