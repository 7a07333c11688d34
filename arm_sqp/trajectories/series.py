"""The trajectories of a solve or a closed-loop run: time grids and named series with units
(:class:`Trajectories`), and how a result becomes one (:func:`from_solve`,
:func:`from_closed_loop`).

A :class:`Trajectories` holds one or more time grids (``t``; a closed loop also ``t_h``, the
controller's intervals inside each sample) and named series on them: *node* series have one
row per time of their grid (states), *interval* series one row per interval, the row of
interval ``k`` belonging to ``[t_k, t_{k+1})`` (piecewise-constant inputs, and the
measurement-to-input timings of sample ``k``).  Every column carries its unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Series:
    """One named block of columns on a time grid of a :class:`Trajectories`.

    Attributes
    ----------
    name : str
        Key in the files, e.g. ``"X"``.
    values : np.ndarray, shape (rows, len(columns))
        ``rows`` is the grid's length (node series) or one less (interval series).
    columns, units : tuple of str
        Column names and their units, e.g. ``("q_joint1", "dq_joint1")``, ``("rad", "rad/s")``.
    grid : str
        Name of the time grid the rows belong to (``"t"`` by default).
    """

    name: str
    values: np.ndarray
    columns: tuple[str, ...]
    units: tuple[str, ...]
    grid: str = "t"


@dataclass(frozen=True)
class Trajectories:
    """Time grids [s] by name, node and interval series on them, and metadata."""

    grids: dict[str, np.ndarray]
    series: tuple[Series, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for s in self.series:
            if s.grid not in self.grids:
                raise InputError(f"series {s.name} is on grid {s.grid!r}, which is not given")
            n = len(self.grids[s.grid]) - 1
            if s.values.ndim != 2 or s.values.shape[0] not in (n, n + 1):
                raise InputError(
                    f"series {s.name} has shape {s.values.shape}; it needs {n + 1} rows (one "
                    f"per time of grid {s.grid}) or {n} (one per interval)"
                )
            if not len(s.columns) == len(s.units) == s.values.shape[1]:
                raise InputError(f"series {s.name}: one name and one unit per column needed")

    def is_node(self, s: Series) -> bool:
        """True when ``s`` has one row per time of its grid (else one per interval)."""
        return s.values.shape[0] == len(self.grids[s.grid])

    def __getitem__(self, name: str) -> Series:
        """The series called ``name`` (``traj["X"].values``)."""
        for s in self.series:
            if s.name == name:
                return s
        raise KeyError(f"no series {name!r}; the series are {', '.join(self.names)}")

    @property
    def names(self) -> tuple[str, ...]:
        """The series' names, in order."""
        return tuple(s.name for s in self.series)

    def times(self, name: str) -> np.ndarray:
        """Time [s] of each row of series ``name``: its grid, without the last time for an
        interval series (the row of interval ``k`` starts at ``t_k``)."""
        s = self[name]
        return np.asarray(self.grids[s.grid], float)[: s.values.shape[0]]


def joint_units(model: Any, nq: int | None = None) -> list[tuple[str, str, str]]:
    """``(position, velocity, effort)`` units per joint: ``("rad", "rad/s", "Nm")``, or
    ``("m", "m/s", "N")`` for the prismatic joints of a Pinocchio model."""
    nq = model.nq if nq is None else nq
    pin_model = getattr(model, "model", None)
    kinds = []
    for joint in list(getattr(pin_model, "joints", []))[1:]:
        name = joint.shortname()
        kinds.append("P" if ("Prismatic" in name or name.startswith("JointModelP")) else "R")
    kinds = kinds[:nq] + ["R"] * (nq - len(kinds))
    table = {"R": ("rad", "rad/s", "Nm"), "P": ("m", "m/s", "N")}
    return [table[k] for k in kinds]


def state_series(name: str, values: np.ndarray, model: Any, prefix: str = "") -> Series:
    """States ``[q, dq]`` of ``model`` as a series with joint names and units."""
    units = joint_units(model)
    names = list(model.joint_names)
    columns = [f"{prefix}q_{j}" for j in names] + [f"{prefix}dq_{j}" for j in names]
    unit_row = [u[0] for u in units] + [u[1] for u in units]
    return Series(name, np.asarray(values, float), tuple(columns), tuple(unit_row))


def input_series(name: str, values: np.ndarray, model: Any) -> Series:
    """Joint torques (forces for prismatic joints) as a series."""
    units = tuple(u[2] for u in joint_units(model))
    return Series(
        name, np.asarray(values, float), tuple(f"tau_{j}" for j in model.joint_names), units
    )


def from_solve(ocp: Any, res: Any, meta: dict | None = None) -> Trajectories:
    """The nodes ``X``, inputs ``U`` and the input rollout of an SQP solve.

    ``X_rollout`` is ``U`` simulated from ``x0`` with the OCP's integrator: it equals ``X`` when
    the continuity constraints hold, and departs from it on an open-loop unstable arm.
    """
    model = ocp.model
    t = np.asarray(res.times, float)
    h = np.diff(t)
    rollout = ocp.make_integrator().simulate(model, ocp.x0, res.U, h)
    info = {
        "kind": "open-loop solve",
        "ocp": ocp.name,
        "integrator": ocp.integrator,
        "substeps": ocp.substeps,
        "N": ocp.N,
        "t_final_s": float(res.t_final),
        "status": res.status,
        "objective": float(res.objective),
        "model": model.name,
        "x0": ocp.x0,
        "x_goal": ocp.x_goal,
        "inputs": "U[k] is held on [t_k, t_k+1)",
    }
    info.update(meta or {})
    return Trajectories(
        {"t": t},
        (
            state_series("X", res.X, model),
            state_series("X_rollout", rollout, model, prefix="rollout_"),
            input_series("U", res.U, model),
        ),
        info,
    )


def from_closed_loop(res: Any, model: Any, meta: dict | None = None) -> Trajectories:
    """A closed loop: on the sample grid ``t`` the true states ``X``, the measurements ``Y``
    (``Y[k]`` of ``X[k]``) and per sample the timings and the fallback flag; on the controller
    grid ``t_h`` (every ``h``) the true states ``X_path`` and the applied inputs ``U``."""
    cfg = res.config
    K = res.samples_run
    timings = np.column_stack(
        [res.prepare_s, res.feedback_s, res.prepare_s + res.feedback_s, res.qp_iterations]
    ).reshape(K, 4)
    fallback = np.array([1.0 if f else 0.0 for f in res.fallback]).reshape(K, 1)
    info = {
        "kind": "closed loop",
        "scenario": cfg.scenario,
        "N": cfg.N,
        "h_s": cfg.h,
        "sample_time_s": cfg.sample_time,
        "noise_std": cfg.noise_std if cfg.has_noise else 0.0,
        "seed": cfg.seed,
        "status": res.status,
        "model": model.name,
        "x0": np.asarray(cfg.x0, float),
        "x_goal": np.asarray(res.x_goal, float),
        "samples": "row k of timing and fallback belongs to sample k, measured at t_k",
        "fallback_reasons": list(res.fallback),
    }
    info.update(meta or {})
    t_h = np.arange(res.X_path.shape[0]) * float(cfg.h)
    return Trajectories(
        {"t": np.asarray(res.times, float), "t_h": t_h},
        (
            state_series("X", res.X, model),
            state_series("Y", res.Y, model, prefix="measured_"),
            Series(
                "timing",
                timings,
                ("prepare", "feedback", "rti_step", "qp_iterations"),
                ("s", "s", "s", "1"),
            ),
            Series("fallback", fallback, ("fallback",), ("1",)),
            Series("X_path", *_columns(state_series("X_path", res.X_path, model, "path_")), "t_h"),
            Series("U", *_columns(input_series("U", res.U, model)), "t_h"),
        ),
        info,
    )


def _columns(s: Series) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
    return s.values, s.columns, s.units
