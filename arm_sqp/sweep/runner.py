"""One run of a sweep, as a worker does it: models and controllers cached, one row out.

Each worker process keeps the plant model per arm and, per controller key, the controller's
model and its :class:`~arm_sqp.mpc.rti.RTIController` (a small LRU cache).  The controller key is
every :class:`~arm_sqp.mpc.closed_loop.ClosedLoopConfig` field except those that only concern the
plant and the loop (:data:`LOOP_FIELDS`), plus the arm and the mismatch values: a new field
lands in the key (a rebuild, never a wrong reuse).  A reused controller is
:meth:`~arm_sqp.mpc.rti.RTIController.reset` first, so a run's row does not depend on what the
worker ran before (``tests/test_sweep.py`` checks a run alone against the same run after
others).

:func:`run_metrics` is the one place that reads a
:class:`~arm_sqp.mpc.closed_loop.ClosedLoopResult` into table columns.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ArmSQPError, InputError
from ..model.base import ArmModel
from ..mpc.closed_loop import ClosedLoopConfig, ClosedLoopResult, build_controller, run_closed_loop
from .mismatch import controller_model
from .spec import PlannedRun, apply_values

LOOP_FIELDS = (
    "x0",
    "max_samples",
    "tol",
    "stop_on",
    "converge",
    "stay_time",
    "apply",
    "plant_substeps",
    "plant_method",
    "plant",
    "noise_std",
    "seed",
    "max_fallbacks",
)
"""Config fields that do not change the controller (a reused one is re-initialised)."""
TIMING_COLUMNS = ("rti_median_ms", "rti_p99_ms", "wall_s", "deadline_misses")
"""Measured times and the count made from them (steps longer than the sample): the only
columns that differ between repeated sweeps (a stall of the machine adds a deadline miss)."""
METRIC_COLUMNS = (
    "status",
    "converged",
    "convergence_time_s",
    "converged_true",
    "convergence_time_true_s",
    "converged_measured",
    "convergence_time_measured_s",
    "final_error_true",
    "final_error_measured",
    "max_violation",
    "saturation_fraction",
    "fallbacks",
    "deadline_misses",
    "samples_run",
    *TIMING_COLUMNS[:2],
    "error",
    "wall_s",
)
"""Columns every row has after the run number and the swept inputs."""
CACHE_SIZE = 8


@dataclass(frozen=True)
class ArmSpec:
    """Which arm: ``kind`` pinocchio or closed-form, an example-robot-data name or a URDF."""

    kind: str = "pinocchio"
    robot: str | None = None
    urdf: str | None = None

    def urdf_path(self) -> Path | None:
        """The URDF the arm is read from (None for the closed form)."""
        if self.kind == "closed-form":
            return None
        if self.robot:
            from ..model.robots import robot_urdf

            return robot_urdf(self.robot)
        from ..model.arm import PACKAGED_URDF

        return Path(self.urdf) if self.urdf else PACKAGED_URDF

    def identity(self) -> dict:
        """What the arm's model is made of, beyond its name: the SHA-256 of the URDF's bytes,
        and for an example-robot-data arm the package's version (a resumed sweep must find
        the same, or its table would mix two models)."""
        from ..limits import current_limits
        from ..model.urdf_check import check_file_size

        path = self.urdf_path()
        if path is None:
            return {"model": "closed-form"}
        h = hashlib.sha256()
        try:
            check_file_size(path, current_limits())  # as loading it would, before reading it
            with path.open("rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
        except OSError as exc:
            raise InputError(f"cannot read the URDF {path}: {exc.strerror}") from None
        digest = h.hexdigest()
        out = {"urdf": str(path), "urdf_sha256": digest}
        if self.robot:
            out["robot_package"] = robot_package_version()
        return out

    def load(self) -> ArmModel:
        if self.kind == "closed-form":
            from ..model.lagrangian import LagrangianArm

            return LagrangianArm.exact()
        if self.robot:
            from ..model.robots import load_robot

            return load_robot(self.robot)
        from ..model.arm import Arm

        return Arm.from_urdf(self.urdf)


def robot_package_version() -> str:
    """The installed example-robot-data's version ("unknown" when it does not say)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("example-robot-data")
    except PackageNotFoundError:
        return "unknown"


def sweep_fingerprint(spec, identity: dict) -> str:
    """Short hash of the spec and of the arm's :meth:`ArmSpec.identity`: a resumed sweep must
    have the same one."""
    text = json.dumps({"spec": spec.to_dict(), "arm": identity}, sort_keys=True)
    return f"{zlib.crc32(text.encode()):08x}"


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (pickled to it)."""

    base: ClosedLoopConfig
    arm: ArmSpec
    run: PlannedRun


class WorkerCache:
    """Plant models per arm and controllers per key, in one worker process."""

    def __init__(self, size: int = CACHE_SIZE) -> None:
        self.size = size
        self.plants: dict[ArmSpec, ArmModel] = {}
        self.controllers: OrderedDict[str, tuple] = OrderedDict()
        self.built = 0
        self.reused = 0

    def plant(self, arm: ArmSpec) -> ArmModel:
        if arm not in self.plants:
            self.plants[arm] = arm.load()
        return self.plants[arm]

    def controller(self, arm: ArmSpec, config: ClosedLoopConfig, values: dict):
        """``(controller, key)`` for ``config``: a cached one reset, or a new one."""
        key = controller_key(arm, config, values)
        hit = self.controllers.get(key)
        if hit is not None:
            self.controllers.move_to_end(key)
            hit.reset()
            self.reused += 1
            return hit
        plant = self.plant(arm)
        mismatch = {k: v for k, v in values.items() if k.startswith("mismatch.")}
        model = controller_model(plant, mismatch) if mismatch else None
        ctrl = build_controller(config, plant, model)
        self.controllers[key] = ctrl
        while len(self.controllers) > self.size:
            self.controllers.popitem(last=False)
        self.built += 1
        return ctrl


def controller_key(arm: ArmSpec, config: ClosedLoopConfig, values: dict) -> str:
    """What determines the controller: the arm, the mismatch and the non-loop config fields."""
    parts = [repr(arm)]
    parts += [f"{k}={v!r}" for k, v in sorted(values.items()) if k.startswith("mismatch.")]
    for f in dataclasses.fields(config):
        if f.name not in LOOP_FIELDS:
            parts.append(f"{f.name}={getattr(config, f.name)!r}")
    return ";".join(parts)


_CACHE = WorkerCache()
"""The cache of this process (each Dask worker process has its own)."""


def converged_at(errors: np.ndarray, tol: float, stay: int) -> int | None:
    """First sample of the first stretch of ``errors < tol`` that lasts ``stay`` more samples
    (the loop's convergence rule, :attr:`ClosedLoopConfig.stay_samples`), or None."""
    streak = 0
    for k, inside in enumerate(np.asarray(errors) < tol):
        streak = streak + 1 if inside else 0
        if streak > stay:
            return k - stay
    return None


def run_metrics(res: ClosedLoopResult, plant: ArmModel) -> dict:
    """The table columns of one finished closed loop (see :data:`METRIC_COLUMNS`).

    ``status`` is the loop's (``converged``, ``max_samples``, ``initial_solve_failed``,
    ``controller_failed``), or ``diverged`` when a plant state is not finite; ``converged`` and
    ``convergence_time_s`` follow the config's ``stop_on``; ``*_true`` and ``*_measured`` apply
    the same rule (``tol``, ``converge``, ``stay_time``) to the true and the measured error of
    the samples the loop ran.  ``max_violation`` is the largest excess of the true states
    (every controller interval) over the plant's joint limits and of the inputs over their
    bounds (0 when inside); the saturation fraction is the share of applied inputs with a
    component within 1e-6 of its range of a bound; RTI times are preparation + feedback per
    sample [ms].
    """
    cfg = res.config
    X = res.X_path
    finite = bool(np.all(np.isfinite(X)))
    x_lo = np.concatenate([plant.position_lower, -np.asarray(plant.velocity_limit)])
    x_hi = np.concatenate([plant.position_upper, np.asarray(plant.velocity_limit)])
    U = res.U
    with np.errstate(invalid="ignore"):
        viol = max(
            float(np.max(X - x_hi, initial=0.0)),
            float(np.max(x_lo - X, initial=0.0)),
            res.max_input_violation,
        )
        span = np.where(np.isfinite(res.u_upper - res.u_lower), res.u_upper - res.u_lower, 1.0)
        at_bound = (np.abs(U - res.u_upper) <= 1e-6 * span) | (
            np.abs(U - res.u_lower) <= 1e-6 * span
        )
    stay = cfg.stay_samples
    at = {
        "true": converged_at(res.errors, cfg.tol, stay),
        "measured": converged_at(res.measured_errors, cfg.tol, stay),
    }
    rti = res.step_s * 1e3
    return {
        "status": res.status if finite else "diverged",
        "converged": bool(res.converged),
        "convergence_time_s": _or_nan(res.convergence_time_s),
        "converged_true": at["true"] is not None,
        "convergence_time_true_s": _time(at["true"], cfg.sample_time),
        "converged_measured": at["measured"] is not None,
        "convergence_time_measured_s": _time(at["measured"], cfg.sample_time),
        "final_error_true": res.final_error,
        "final_error_measured": res.final_measured_error,
        "max_violation": viol,
        "saturation_fraction": float(np.mean(np.any(at_bound, axis=1))) if U.size else 0.0,
        "fallbacks": res.fallback_samples,
        "deadline_misses": res.deadline_misses,
        "samples_run": res.samples_run,
        "rti_median_ms": float(np.median(rti)) if rti.size else np.nan,
        "rti_p99_ms": float(np.percentile(rti, 99)) if rti.size else np.nan,
        "error": "",
    }


def _or_nan(value: float | None) -> float:
    return np.nan if value is None else float(value)


def _time(sample: int | None, sample_time: float) -> float:
    return np.nan if sample is None else float(sample * sample_time)


def failed_metrics(exc: BaseException) -> dict:
    """The columns of a run that raised: status ``error`` and the message."""
    text = str(exc).strip().splitlines()
    row = {c: np.nan for c in METRIC_COLUMNS}
    row.update(
        status="error",
        converged=False,
        converged_true=False,
        converged_measured=False,
        fallbacks=0,
        deadline_misses=0,
        samples_run=0,
        error=f"{type(exc).__name__}: {text[0] if text else ''}",
    )
    return row


def check_runnable(task: RunTask, plant: ArmModel) -> None:
    """Build ``task``'s controller as a worker would (its model, OCP and start), raising
    InputError with the reason when it cannot run; the controller is kept for reuse in this
    process."""
    cache = WorkerCache()
    cache.plants[task.arm] = plant
    try:
        _controller_for(task, cache)
    except Exception as exc:
        values = task.run.values
        shown = ", ".join(f"{k} = {v!r}" for k, v in values.items()) or "the base configuration"
        text = str(exc).strip().splitlines()
        why = text[0] if text else type(exc).__name__
        if not isinstance(exc, ArmSQPError):
            why = f"{type(exc).__name__}: {why}"
        raise InputError(
            f"run {task.run.run} ({shown}) cannot run, so the sweep is refused before it "
            f"starts: {why}"
        ) from None


def _controller_for(task: RunTask, cache: WorkerCache):
    """``(config, controller)`` of ``task`` from ``cache``, its start checked in the bounds."""
    config = apply_values(task.base, task.run.values).resolved(cache.plant(task.arm))
    ctrl = cache.controller(task.arm, config, task.run.values)
    dataclasses.replace(ctrl.ocp, x0=np.asarray(config.x0, float))  # x0 within bounds
    return config, ctrl


def execute(task: RunTask, cache: WorkerCache | None = None) -> dict:
    """Run one planned closed loop; a row (never raises for a failing run)."""
    return _execute(task, _CACHE if cache is None else cache)[0]


def _execute(task: RunTask, cache: WorkerCache) -> tuple[dict, ClosedLoopResult | None]:
    t0 = time.perf_counter()
    values = task.run.values
    res = None
    try:
        config, ctrl = _controller_for(task, cache)
        res = run_closed_loop(config, cache.plant(task.arm), controller=ctrl)
        metrics = run_metrics(res, cache.plant(task.arm))
    except Exception as exc:  # a failing run is a row with its error, not a crashed sweep
        metrics = failed_metrics(exc)
    metrics["wall_s"] = time.perf_counter() - t0
    row = {"run": task.run.run, **values}
    row.update({c: metrics[c] for c in METRIC_COLUMNS})
    return row, res


def execute_on_worker(task: RunTask) -> dict:
    """What Dask calls: :func:`execute` with this process's cache."""
    return execute(task)


def run_alone(task: RunTask) -> tuple[dict, ClosedLoopResult | None, ArmModel]:
    """One run on a fresh cache: its row, the closed-loop result (None if it raised), the
    plant model (for figures)."""
    cache = WorkerCache()
    row, res = _execute(task, cache)
    return row, res, cache.plant(task.arm)
