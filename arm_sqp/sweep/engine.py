"""Running a sweep on Dask: an embedded ``LocalCluster`` or an existing scheduler.

:func:`prepare_sweep` checks everything (spec, names, every planned configuration, and that
the first run's controller can be built) before anything runs.  :func:`run_sweep` submits one
Dask task per unfinished run (:func:`~arm_sqp.sweep.runner.execute_on_worker`), records each
row as it finishes
(:class:`~arm_sqp.sweep.table.ResultTable`) and draws a progress bar.  Worker processes keep
their models and controllers between runs (:class:`~arm_sqp.sweep.runner.WorkerCache`).

Faults: a run that raises is a row with its error (the worker catches it).  A worker process
that dies takes its running tasks with it; the scheduler moves them to another worker (up to
``distributed.scheduler.allowed-failures`` times), and a task that still comes back as lost is
submitted again here, up to ``retries`` times.  Rows are keyed by run number, so each run is
recorded exactly once.

Determinism: the plan is fixed by the spec's seed and every run starts from a reset controller,
so tables agree bit for bit whatever the number of workers, except the measured times
(:data:`~arm_sqp.sweep.runner.TIMING_COLUMNS`).  Worker processes are single-threaded
(``threads_per_worker=1``; distributed also sets ``OMP_NUM_THREADS=1`` in them).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..errors import DependencyError, InputError
from .mismatch import mismatch_names
from .progress import ProgressBar
from .runner import (
    METRIC_COLUMNS,
    ArmSpec,
    RunTask,
    check_runnable,
    execute_on_worker,
    failed_metrics,
    sweep_fingerprint,
)
from .spec import PlannedRun, SweepSpec, base_config, check_names, plan_runs
from .table import META_NAME, METRIC_TYPES, ResultTable, refuse_existing, value_type

EXTRA = "pip install 'arm-sqp[sweep]'"


def require_sweep_extra() -> None:
    """One-line error naming the missing package and the extra that installs it."""
    import importlib

    for name in ("dask", "distributed", "pandas", "pyarrow"):
        try:
            importlib.import_module(name)
        except ImportError:
            raise DependencyError(f"sweeps need {name}, which is not installed: {EXTRA}") from None


@dataclass
class PreparedSweep:
    """A checked sweep: spec, base configuration, arm (and what its model is made of,
    :meth:`~arm_sqp.sweep.runner.ArmSpec.identity`), plan, column types."""

    spec: SweepSpec
    base: Any
    arm: ArmSpec
    plan: list[PlannedRun]
    types: dict
    identity: dict = field(default_factory=dict)

    @property
    def fingerprint(self) -> str:
        """Hash of the spec and the arm's identity (:func:`.runner.sweep_fingerprint`)."""
        return sweep_fingerprint(self.spec, self.identity)

    def task(self, run: int) -> RunTask:
        if not 0 <= run < len(self.plan):
            raise InputError(f"run {run} is not in the plan (runs 0..{len(self.plan) - 1})")
        return RunTask(self.base, self.arm, self.plan[run])

    def meta(self) -> dict:
        return {
            "fingerprint": self.fingerprint,
            "spec": self.spec.to_dict(),
            "arm": self.identity,
            "runs": len(self.plan),
            "columns": self.types,
        }


def prepare_sweep(spec: SweepSpec) -> PreparedSweep:
    """Validate ``spec`` completely and draw its plan (nothing runs)."""
    spec.check_plan_size()  # first: before the arm is loaded
    arm = ArmSpec(spec.model, spec.robot, spec.urdf)
    identity = arm.identity()  # before loading: the bytes the model is built from
    model = arm.load()
    base = base_config(spec).resolved(model)  # the arm's default start and goal
    check_names(spec, base, mismatch_names(model))
    plan = plan_runs(spec, base)
    types = {"run": "int"}
    for name in spec.params:
        types[name] = value_type([r.values[name] for r in plan])
    types.update({c: METRIC_TYPES[c] for c in METRIC_COLUMNS})
    prepared = PreparedSweep(spec, base, arm, plan, types, identity)
    check_runnable(prepared.task(0), model)  # a plan that cannot start never reaches a pool
    return prepared


def check_same_arm(directory: str | Path, prepared: PreparedSweep) -> None:
    """Refuse to resume a sweep whose arm's model changed since it started (the same spec on
    an edited URDF or another example-robot-data release): its table would mix two models."""
    path = Path(directory) / META_NAME
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return  # missing or unreadable: the table's own checks say so
    if not isinstance(old, dict) or old.get("spec") != prepared.spec.to_dict():
        return
    before, now = old.get("arm") or {}, prepared.identity
    if before == now:
        return
    if before.get("urdf_sha256") != now.get("urdf_sha256"):
        sha = f"SHA-256 {str(before.get('urdf_sha256'))[:12]} then, {now['urdf_sha256'][:12]} now"
        what = f"the URDF {now.get('urdf')} has changed since this sweep started ({sha})"
    elif before.get("robot_package") != now.get("robot_package"):
        what = (
            f"example-robot-data is {now.get('robot_package')} now, "
            f"{before.get('robot_package')} when this sweep started"
        )
    else:
        what = "the arm's model has changed since this sweep started"
    raise InputError(
        f"cannot resume {directory}: {what}; its finished runs used the other model "
        "(restore it, or start a new sweep with another --out)"
    )


@contextlib.contextmanager
def dask_client(
    workers: int | None = None, scheduler: str | None = None, scheduler_file: str | None = None
) -> Iterator:
    """A ``distributed.Client``: on an existing scheduler (address or scheduler file), or on
    an embedded ``LocalCluster`` of ``workers`` single-threaded worker processes."""
    require_sweep_extra()
    from distributed import Client

    if scheduler or scheduler_file:
        where = scheduler or scheduler_file
        try:
            client = Client(address=scheduler, scheduler_file=scheduler_file, timeout="5s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler {where}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    cluster = local_cluster(worker_count(workers, 1) if workers is None else workers)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def worker_count(asked: int | None, runs: int) -> int:
    """Worker processes of an embedded cluster for ``runs`` runs: ``asked`` (default the CPU
    count), but never more than the runs (a worker without a run only costs its start) nor
    than the CPUs (single-threaded workers beyond them only share the cores)."""
    if asked is not None and (isinstance(asked, bool) or int(asked) != asked or asked < 1):
        raise InputError(f"--workers must be a positive integer, got {asked}")
    cpus = os.cpu_count() or 1
    return max(1, min(cpus if asked is None else int(asked), cpus, runs))


def local_cluster(workers: int):
    """The embedded ``LocalCluster``: ``workers`` single-threaded worker processes."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    )


def dashboard_address(client) -> str | None:
    """The dashboard URL, or None when the scheduler runs none (bokeh missing)."""
    services = client.scheduler_info().get("services", {})
    return client.dashboard_link if "dashboard" in services else None


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did: the table, where it is, how many runs were new."""

    table: Any  # pandas.DataFrame
    directory: Path
    prepared: PreparedSweep
    new_runs: int
    dashboard: str | None


def run_sweep(
    prepared: PreparedSweep,
    directory: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    scheduler_file: str | None = None,
    resume: bool = False,
    progress: TextIO | None = sys.stderr,
    on_row: Callable[[dict], None] | None = None,
    on_start: Callable[[str | None, int | None], None] | None = None,
    retries: int = 3,
) -> SweepOutcome:
    """Run every unfinished run of ``prepared`` on Dask, writing results into ``directory``.

    Parameters
    ----------
    workers : worker processes of the embedded LocalCluster (default the CPU count); at
        most one per unfinished run and one per CPU (:func:`worker_count`).
    scheduler, scheduler_file : an existing Dask scheduler instead.
    resume : continue the sweep already in ``directory`` (its finished runs are kept).
    progress : stream of the progress bar (None: none).
    on_row : called with each new row (after it is on disk).
    on_start : called with the dashboard address (None if none) and the number of worker
        processes of an embedded cluster (None on an existing scheduler) once the client is up.
    retries : resubmissions of a run whose worker was lost beyond the scheduler's own retries.
    """
    require_sweep_extra()
    table = None
    if resume:
        check_same_arm(directory, prepared)
        table = ResultTable(directory, prepared.types, prepared.meta(), resume=True,
                            plan=prepared.plan)  # fmt: skip
        todo = [r for r in prepared.plan if r.run not in table.done]
    else:
        refuse_existing(directory)  # before a cluster is started
        todo = list(prepared.plan)
    workers = None if scheduler or scheduler_file else worker_count(workers, len(todo))
    bar = ProgressBar(len(prepared.plan), len(prepared.plan) - len(todo), progress)
    fp = prepared.fingerprint
    dashboard = None
    try:
        with contextlib.ExitStack() as stack:
            client = (
                stack.enter_context(dask_client(workers, scheduler, scheduler_file))
                if todo
                else None
            )
            if table is None:  # the client is up: now the files are created
                table = ResultTable(directory, prepared.types, prepared.meta(), resume=False,
                                    plan=prepared.plan)  # fmt: skip
            if client is not None:
                dashboard = dashboard_address(client)
                if on_start is not None:
                    on_start(dashboard, workers)
                _collect(client, prepared, todo, table, bar, fp, retries, on_row)
    finally:
        bar.close()
        frame = table.close() if table is not None else None
    return SweepOutcome(frame, Path(directory), prepared, len(todo), dashboard)


def _collect(client, prepared, todo, table, bar, fp: str, retries: int, on_row) -> None:
    """Submit ``todo``, record rows as they finish, resubmit runs whose worker was lost."""
    from distributed import as_completed

    attempts = {r.run: 0 for r in todo}
    owner: dict[str, PlannedRun] = {}

    def submit(run: PlannedRun):
        key = f"arm-sqp-run-{fp}-{run.run}-{attempts[run.run]}"
        fut = client.submit(execute_on_worker, prepared.task(run.run), key=key)
        owner[fut.key] = run
        return fut

    pending = as_completed([submit(r) for r in todo])
    for fut in pending:
        run = owner.pop(fut.key)
        try:
            row = fut.result()
        except Exception as exc:  # the worker was lost (KilledWorker, ...)
            attempts[run.run] += 1
            if attempts[run.run] <= retries:
                pending.add(submit(run))
                continue
            row = {"run": run.run, **run.values, **failed_metrics(exc), "wall_s": 0.0}
        fut.release()
        table.add(row)
        bar.update(bool(row["converged"]))
        if on_row is not None:
            on_row(row)
