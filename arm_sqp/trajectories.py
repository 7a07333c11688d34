"""Trajectories of a solve or a closed-loop run as files: ``.npz``, ``.csv`` or ``.json``.

A :class:`Trajectories` holds one or more time grids (``t``; a closed loop also ``t_h``, the
controller's intervals inside each sample) and named series on them: *node* series have one
row per time of their grid (states), *interval* series one row per interval, the row of
interval ``k`` belonging to ``[t_k, t_{k+1})`` (piecewise-constant inputs, and the
measurement-to-input timings of sample ``k``).  Every column carries its unit.

File layouts (chosen by the extension of the path):

* ``.npz``: one array per grid (``t``, ...) and per series (``X``, ``U``, ...), with
  ``<name>_columns``, ``<name>_units`` and ``<name>_grid`` (strings) and ``meta`` (a JSON
  string); loads with ``numpy.load(path)`` (no pickle).
* ``.csv``: ``#`` comment lines with the metadata, then a header ``t [s],q_joint1 [rad],...``
  and one row per time of all grids together; a column is empty on the rows that are not
  times of its series (and on the last row for interval series).
* ``.json``: ``{"meta", "grids": {name: times}, "series": {name: {"grid", "rows",
  "columns", "units", "values"}}}`` with ``rows`` ``"node"`` or ``"interval"``; non-finite
  numbers become ``null``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

SAVE_FORMATS = (".npz", ".csv", ".json")
"""File extensions :func:`save` understands."""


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


def check_save_path(path: str | Path, option: str = "path") -> str:
    """The extension of ``path`` after checking :func:`save` can write that format."""
    suffix = Path(path).suffix.lower()
    if suffix not in SAVE_FORMATS:
        raise InputError(
            f"{option} {path}: unknown file type {suffix or '(none)'!r}; use one of "
            f"{', '.join(SAVE_FORMATS)}"
        )
    return suffix


def save(traj: Trajectories, path: str | Path) -> Path:
    """Write ``traj`` to ``path`` (missing folders created) in the format its extension names
    (see the module doc)."""
    path = Path(path)
    suffix = check_save_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npz":
        arrays: dict[str, np.ndarray] = {k: np.asarray(v, float) for k, v in traj.grids.items()}
        for s in traj.series:
            arrays[s.name] = s.values
            arrays[f"{s.name}_columns"] = np.array(s.columns, dtype=str)
            arrays[f"{s.name}_units"] = np.array(s.units, dtype=str)
            arrays[f"{s.name}_grid"] = np.array(s.grid, dtype=str)
        arrays["meta"] = np.array(json.dumps(_plain(traj.meta)))
        with path.open("wb") as fh:
            np.savez(fh, **arrays)
    elif suffix == ".json":
        doc = {
            "meta": _plain(traj.meta),
            "grids": {k: _plain(v) for k, v in traj.grids.items()},
            "time_unit": "s",
            "series": {
                s.name: {
                    "grid": s.grid,
                    "rows": "node" if traj.is_node(s) else "interval",
                    "columns": list(s.columns),
                    "units": list(s.units),
                    "values": _plain(s.values),
                }
                for s in traj.series
            },
        }
        path.write_text(json.dumps(doc, allow_nan=False), encoding="utf-8")
    else:
        path.write_text(_csv_text(traj), encoding="utf-8")
    return path


def _csv_text(traj: Trajectories) -> str:
    """One row per time of all grids together (times within 1e-9 s are one row)."""
    times = np.unique(np.concatenate([np.asarray(g, float) for g in traj.grids.values()]))
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    times = times[keep]
    table = np.full((len(times), sum(len(s.columns) for s in traj.series)), np.nan)
    filled = np.zeros(table.shape, dtype=bool)
    col = 0
    for s in traj.series:
        grid = np.asarray(traj.grids[s.grid], float)[: s.values.shape[0]]
        rows = np.clip(np.searchsorted(times, grid - 1e-9), 0, len(times) - 1)
        table[rows, col : col + s.values.shape[1]] = s.values
        filled[rows, col : col + s.values.shape[1]] = True
        col += s.values.shape[1]
    buf = io.StringIO()
    for key, value in traj.meta.items():
        buf.write(f"# {key}: {json.dumps(_plain(value), allow_nan=False)}\n")
    buf.write("# interval columns (inputs, timings) hold for [t_k, t_k+1); empty: no value\n")
    writer = csv.writer(buf, lineterminator="\n")
    header = ["t [s]"]
    for s in traj.series:
        header += [f"{c} [{u}]" for c, u in zip(s.columns, s.units, strict=True)]
    writer.writerow(header)
    for t, row, has in zip(times, table, filled, strict=True):
        cells = [repr(float(v)) if f else "" for v, f in zip(row, has, strict=True)]
        writer.writerow([repr(float(t)), *cells])
    return buf.getvalue()


def _plain(value: Any) -> Any:
    """numpy -> Python, non-finite floats -> None (strict JSON)."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


__all__ = [
    "SAVE_FORMATS",
    "Series",
    "Trajectories",
    "check_save_path",
    "from_closed_loop",
    "from_solve",
    "input_series",
    "joint_units",
    "save",
    "state_series",
]
