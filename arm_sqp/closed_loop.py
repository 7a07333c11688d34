"""Closed-loop NMPC runs: the report's four scenarios, the loop, and its result.

Scenarios (SPEC section 4): ``nominal`` (exact model, exact state), ``mismatch`` (the
controller's model has b1 = 180, b2 = 45 while the plant is exact), ``noise`` (additive white
Gaussian measurement noise of standard deviation ``noise_std``), ``mismatch+noise``.  The
controller solves OCP (16) with RK4, N = 60, sampling time 0.1 s, two substeps, Q = 10 I,
R = 0.1 I, P = 1e8 I; the loop stops when ``||x - x_goal|| < tol`` (true plant state) or after
``samples`` samples.

Models: with ``model="closed-form"`` the plant is :meth:`LagrangianArm.exact` and the mismatched
controller is the same with b1 = 180, b2 = 45 (exactly the report's).  With
``model="pinocchio"`` (any URDF) the plant is the URDF arm and the mismatched controller is the
same URDF with masses, inertias and armature scaled by ``mismatch_scale`` (0.9 gives the report's
b1, b2 for the packaged arm), written by :func:`arm_sqp.urdf_tools.scale_inertia`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arm import Arm
from .errors import InputError
from .kernels import DYNAMICS
from .lagrangian import LagrangianArm
from .model import ArmModel
from .ocp import OCP, REPORT_GOAL, REPORT_X0, terminal_penalty_ocp
from .plant import Plant
from .rti import RTIController, RTIOptions

SCENARIOS = ("nominal", "mismatch", "noise", "mismatch+noise")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Settings of a closed-loop run (the report's values by default).

    Attributes
    ----------
    scenario : one of :data:`SCENARIOS`
    x0, x_goal : start and goal state
    samples : int, maximum number of samples
    tol : float, stop when ``||x - x_goal|| < tol``
    dt : float, sampling time [s] (= controller interval length)
    N : int, controller horizon (intervals)
    substeps : int, RK4 steps per interval in the controller
    plant_substeps : int, RK4 steps per sample in the plant
    plant_method : "rk4" or "adaptive"
    noise_std : float, measurement noise standard deviation (used by the noise scenarios)
    seed : int, noise seed
    Q, R, P : weights of OCP (16)
    mismatch : dict, closed-form parameters of the mismatched controller model
    mismatch_scale : float, inertia scale of the mismatched URDF controller model
    rti : RTIOptions
    dynamics : "compiled" or "interpreted", the controller OCP's ``dynamics``
    """

    scenario: str = "nominal"
    x0: tuple = tuple(REPORT_X0)
    x_goal: tuple = tuple(REPORT_GOAL)
    samples: int = 150
    tol: float = 1e-3
    dt: float = 0.1
    N: int = 60
    substeps: int = 2
    plant_substeps: int = 10
    plant_method: str = "rk4"
    noise_std: float = 1e-3
    seed: int = 0
    Q: float = 10.0
    R: float = 0.1
    P: float = 1e8
    mismatch: dict = field(default_factory=lambda: {"b1": 180.0, "b2": 45.0})
    mismatch_scale: float = 0.9
    rti: RTIOptions = field(default_factory=RTIOptions)
    dynamics: str = "compiled"

    def __post_init__(self) -> None:
        if self.dynamics not in DYNAMICS:
            raise InputError(f"unknown dynamics {self.dynamics!r}; choose one of {DYNAMICS}")
        if self.scenario not in SCENARIOS:
            raise InputError(f"unknown scenario {self.scenario!r}; choose one of {SCENARIOS}")
        if int(self.samples) != self.samples or self.samples < 1:
            raise InputError(f"samples must be a positive integer, got {self.samples}")
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise InputError(f"tol must be positive, got {self.tol}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise InputError(f"noise_std must be a non-negative number, got {self.noise_std}")

    @property
    def has_mismatch(self) -> bool:
        return "mismatch" in self.scenario

    @property
    def has_noise(self) -> bool:
        return "noise" in self.scenario


def scenario_models(config: ClosedLoopConfig, plant_model: ArmModel) -> ArmModel:
    """The controller's model for ``config.scenario`` given the plant's model."""
    if not config.has_mismatch:
        return plant_model
    if isinstance(plant_model, LagrangianArm):
        return plant_model.with_parameters(**config.mismatch)
    if isinstance(plant_model, Arm):
        from .urdf_tools import scale_inertia

        path = scale_inertia(plant_model.urdf_path, config.mismatch_scale)
        try:
            return Arm.from_urdf(
                path,
                locked_joints=plant_model.locked_joints,
                reference_configuration=plant_model.reference_configuration
                if plant_model.locked_joints
                else None,
                end_effector=plant_model.ee_frame,
                package_dirs=plant_model.package_dirs,
                armature=plant_model.armature * config.mismatch_scale,
                name=f"{plant_model.name} (inertia x{config.mismatch_scale:g})",
            )
        finally:
            path.unlink(missing_ok=True)
    raise InputError(f"no mismatch rule for model type {type(plant_model).__name__}")


@dataclass
class ClosedLoopResult:
    """Trajectories and statistics of one closed-loop run.

    Attributes
    ----------
    times : (K+1,) sample times [s]
    X : (K+1, nx) true plant states
    Y : (K, nx) measurements fed to the controller
    U : (K, nu) applied inputs
    prepare_s, feedback_s : (K,) phase times [s]; ``prepare_s[k]`` is the preparation done
        before sample k's measurement
    qp_iterations : (K,) backend iterations per sample
    fallback : list of str, one per sample ("" when the QP solution was used)
    converged : bool, ``||x - x_goal|| < tol`` was reached
    prediction : (X, U) open-loop prediction of the first solve (for figures)
    dynamics : what evaluated the controller's integrator steps (see ``SQPResult.dynamics``)
    """

    config: ClosedLoopConfig
    times: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    U: np.ndarray
    prepare_s: np.ndarray
    feedback_s: np.ndarray
    qp_iterations: np.ndarray
    fallback: list
    converged: bool
    prediction: tuple
    u_lower: np.ndarray
    u_upper: np.ndarray
    x_goal: np.ndarray
    init_status: str
    dynamics: str = ""

    @property
    def steps(self) -> int:
        return int(self.U.shape[0])

    @property
    def errors(self) -> np.ndarray:
        return np.linalg.norm(self.X - self.x_goal, axis=1)

    @property
    def final_error(self) -> float:
        return float(self.errors[-1])

    @property
    def max_input_violation(self) -> float:
        if self.U.size == 0:
            return 0.0
        return float(max(np.max(self.U - self.u_upper), np.max(self.u_lower - self.U), 0.0))

    @property
    def status(self) -> str:
        if self.converged:
            return "converged"
        return "max_samples"

    def summary(self) -> dict:
        """JSON-ready summary (what ``arm-sqp closed-loop --json`` prints)."""
        rti = (self.prepare_s + self.feedback_s) * 1e3
        fb = self.feedback_s * 1e3

        def stats(a):
            if a.size == 0:
                return {"median": None, "p99": None, "max": None}
            return {
                "median": float(np.median(a)),
                "p99": float(np.percentile(a, 99)),
                "max": float(np.max(a)),
            }

        return {
            "scenario": self.config.scenario,
            "status": self.status,
            "converged": self.converged,
            "steps": self.steps,
            "convergence_time_s": self.steps * self.config.dt if self.converged else None,
            "final_error": self.final_error,
            "rti_ms": stats(rti),
            "feedback_ms": stats(fb),
            "prepare_ms": stats(self.prepare_s * 1e3),
            "qp_iterations": {
                "median": float(np.median(self.qp_iterations)) if self.steps else None,
                "max": int(np.max(self.qp_iterations)) if self.steps else None,
            },
            "max_input_violation": self.max_input_violation,
            "fallback_samples": int(sum(1 for f in self.fallback if f)),
            "noise_std": self.config.noise_std if self.config.has_noise else 0.0,
            "seed": self.config.seed,
            "initial_solve": self.init_status,
            "dynamics": self.dynamics,
        }


def controller_ocp(config: ClosedLoopConfig, model: ArmModel, **overrides) -> OCP:
    """OCP (16) as the closed loop uses it (RK4, N, dt, substeps from ``config``)."""
    opts = dict(
        x0=np.asarray(config.x0, float),
        x_goal=np.asarray(config.x_goal, float),
        N=config.N,
        h=config.dt,
        integrator="rk4",
        substeps=config.substeps,
        Q=config.Q,
        R=config.R,
        P=config.P,
        name="closed-loop",
        dynamics=config.dynamics,
    )
    opts.update(overrides)
    return terminal_penalty_ocp(model, **opts)


def run_closed_loop(
    config: ClosedLoopConfig,
    plant_model: ArmModel,
    controller_model: ArmModel | None = None,
    ocp_overrides: dict | None = None,
) -> ClosedLoopResult:
    """Run the closed loop of ``config`` against a plant simulated with ``plant_model``."""
    ctrl_model = controller_model or scenario_models(config, plant_model)
    ocp = controller_ocp(config, ctrl_model, **(ocp_overrides or {}))
    plant = Plant(
        plant_model,
        ocp.x0,
        dt=config.dt,
        substeps=config.plant_substeps,
        method=config.plant_method,
        noise_std=config.noise_std if config.has_noise else 0.0,
        seed=config.seed,
    )
    ctrl = RTIController(ocp, config.rti)
    nx, nu, K = ocp.model.nx, ocp.model.nu, config.samples
    X = np.empty((K + 1, nx))
    Y = np.empty((K, nx))
    U = np.empty((K, nu))
    prep, fb, qpi = np.empty(K), np.empty(K), np.empty(K, dtype=int)
    fallback: list[str] = []
    X[0] = plant.x
    init = ctrl.initialize(plant.measure())
    prediction = ctrl.plan
    prep_time = ctrl.prepare_s
    k, converged = 0, False
    goal = ocp.x_goal
    while k < K:
        if np.linalg.norm(plant.x - goal) < config.tol:
            converged = True
            break
        Y[k] = plant.measure()
        res = ctrl.feedback(Y[k])
        U[k] = res.u
        X[k + 1] = plant.step(res.u)
        prep[k], fb[k], qpi[k] = prep_time, res.feedback_s, res.qp_iterations
        fallback.append(res.fallback)
        ctrl.shift()
        prep_time = ctrl.prepare()
        k += 1
    if not converged and np.linalg.norm(plant.x - goal) < config.tol:
        converged = True
    return ClosedLoopResult(
        config=config,
        times=np.arange(k + 1) * config.dt,
        X=X[: k + 1],
        Y=Y[:k],
        U=U[:k],
        prepare_s=prep[:k],
        feedback_s=fb[:k],
        qp_iterations=qpi[:k],
        fallback=fallback,
        converged=converged,
        prediction=prediction,
        u_lower=ocp.u_lower,
        u_upper=ocp.u_upper,
        x_goal=goal,
        init_status=init.status,
        dynamics=init.dynamics,
    )
