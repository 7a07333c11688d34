"""Trajectories of a solve or a closed-loop run as files: ``.npz``, ``.csv`` or ``.json``.

A :class:`Trajectories` holds one or more time grids (``t``; a closed loop also ``t_h``, the
controller's intervals inside each sample) and named series on them: *node* series have one
row per time of their grid (states), *interval* series one row per interval, the row of
interval ``k`` belonging to ``[t_k, t_{k+1})`` (piecewise-constant inputs, and the
measurement-to-input timings of sample ``k``).  Every column carries its unit.
:func:`save` writes one, :func:`load` reads any of the three files back into the same
structure (``load(path)["X"].values``); ``docs/trajectories.md`` shows how to read the files
with numpy or pandas alone.

File layouts (chosen by the extension of the path):

* ``.npz``: one array per grid (``t``, ...) and per series (``X``, ``U``, ...), with
  ``<name>_columns``, ``<name>_units`` and ``<name>_grid`` (strings), ``grids`` (the grids'
  names) and ``meta`` (a JSON string); loads with ``numpy.load(path)`` (no pickle).
* ``.csv``: the header (``t`` and every series' column names, e.g. ``q_joint1``) on the first
  line, then ``#`` comment lines: ``# units: s,rad,...`` (one unit per column), ``# grids:``
  and ``# series:`` (JSON: the grids' times and which columns are which series on which
  grid, for :func:`load`), one ``# key: value`` line (JSON) per metadata entry; then one row
  per time of all grids together.  A cell is empty where its series has no value (a time of
  another grid; the last time for interval series).  Reads with
  ``numpy.genfromtxt(path, delimiter=",", names=True, comments="#")`` and
  ``pandas.read_csv(path, comment="#")`` (empty cells become NaN).
* ``.json``: ``{"meta", "grids": {name: times}, "series": {name: {"grid", "rows",
  "columns", "units", "values"}}}`` with ``rows`` ``"node"`` or ``"interval"``; non-finite
  numbers become ``null`` (and NaN when loaded).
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
        arrays["grids"] = np.array(list(traj.grids), dtype=str)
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
    """One row per time of all grids together (times within 1e-9 s are one row); the header
    first (so that ``genfromtxt(names=True)`` and pandas read it), the layout and metadata as
    ``#`` lines after it."""
    times = _csv_times(traj.grids)
    table = np.full((len(times), sum(len(s.columns) for s in traj.series)), np.nan)
    filled = np.zeros(table.shape, dtype=bool)
    col = 0
    for s in traj.series:
        rows = _csv_rows(times, traj.grids[s.grid])[: s.values.shape[0]]
        table[rows, col : col + s.values.shape[1]] = s.values
        filled[rows, col : col + s.values.shape[1]] = True
        col += s.values.shape[1]
    header = ["t", *(c for s in traj.series for c in s.columns)]
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise InputError(f"a CSV needs distinct column names; repeated: {', '.join(twice)}")
    layout = [
        ["units", ["s", *(u for s in traj.series for u in s.units)]],
        ["grids", {k: _plain(np.asarray(v, float)) for k, v in traj.grids.items()}],
        ["series", [[s.name, s.grid, _rows_kind(traj, s), len(s.columns)] for s in traj.series]],
    ]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    buf.write(f"# units: {','.join(layout[0][1])}\n")
    for key, value in layout[1:]:
        buf.write(f"# {key}: {json.dumps(value, allow_nan=False)}\n")
    for key, value in traj.meta.items():
        buf.write(f"# {key}: {json.dumps(_plain(value), allow_nan=False)}\n")
    buf.write(
        "# interval columns (inputs, timings) hold for [t_k, t_k+1); an empty cell has no value\n"
    )
    for t, row, has in zip(times, table, filled, strict=True):
        cells = [repr(float(v)) if f else "" for v, f in zip(row, has, strict=True)]
        writer.writerow([repr(float(t)), *cells])
    return buf.getvalue()


_MERGE_S = 1e-9
"""Times of different grids closer than this [s] share one CSV row."""


def _csv_times(grids: dict[str, np.ndarray]) -> np.ndarray:
    times = np.unique(np.concatenate([np.asarray(g, float) for g in grids.values()]))
    return times[np.concatenate([[True], np.diff(times) > _MERGE_S])]


def _csv_rows(times: np.ndarray, grid) -> np.ndarray:
    """The CSV row of each time of ``grid`` (``times``: the rows' times)."""
    grid = np.asarray(grid, float)
    return np.clip(np.searchsorted(times, grid - _MERGE_S), 0, max(len(times) - 1, 0))


def _rows_kind(traj: Trajectories, s: Series) -> str:
    return "node" if traj.is_node(s) else "interval"


# -- reading --------------------------------------------------------------------------------
def load(path: str | Path) -> Trajectories:
    """Read a file that :func:`save` wrote (``.npz``, ``.csv`` or ``.json``) back into a
    :class:`Trajectories`: the same grids, series (values, columns, units, grid) and metadata
    whichever the format (metadata as JSON values: lists for arrays; JSON's ``null`` and the
    CSV's and JSON's non-finite numbers come back as NaN in the values).

    Raises
    ------
    InputError
        For a missing file, an unknown extension or a file that is not in :func:`save`'s
        layout (the message says what is missing).
    """
    path = Path(path)
    suffix = check_save_path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        if suffix == ".npz":
            return _load_npz(path)
        if suffix == ".json":
            return _load_json(path)
        return _load_csv(path)
    except (KeyError, IndexError, ValueError, TypeError) as exc:
        raise InputError(
            f"{path} is not a trajectory file written by arm_sqp ({type(exc).__name__}: {exc})"
        ) from None


def _series(name, values, columns, units, grid) -> Series:
    values = np.asarray(values, dtype=float).reshape(-1, len(columns))
    return Series(str(name), values, tuple(map(str, columns)), tuple(map(str, units)), str(grid))


def _load_npz(path: Path) -> Trajectories:
    with np.load(path, allow_pickle=False) as f:
        names = [k for k in f.files if f"{k}_grid" in f.files]
        series = tuple(
            _series(k, f[k], f[f"{k}_columns"], f[f"{k}_units"], f[f"{k}_grid"]) for k in names
        )
        grid_names = list(f["grids"]) if "grids" in f.files else [s.grid for s in series]
        grids = {str(g): np.asarray(f[str(g)], float) for g in dict.fromkeys(grid_names)}
        meta = json.loads(str(f["meta"]))
    return Trajectories(grids, series, meta)


def _load_json(path: Path) -> Trajectories:
    doc = json.loads(path.read_text(encoding="utf-8"))
    grids = {k: _floats(v) for k, v in doc["grids"].items()}
    series = tuple(
        _series(k, _floats(v["values"]), v["columns"], v["units"], v["grid"])
        for k, v in doc["series"].items()
    )
    return Trajectories(grids, series, doc["meta"])


def _floats(values) -> np.ndarray:
    """JSON numbers (``null`` for a non-finite one) as a float array."""
    return np.array(values, dtype=float)  # None -> nan


def _load_csv(path: Path) -> Trajectories:
    lines = path.read_text(encoding="utf-8").splitlines()
    header = next(csv.reader([lines[0]]))
    notes = {}
    for line in lines[1:]:
        if line.startswith("# ") and ": " in line:
            key, value = line[2:].split(": ", 1)
            notes.setdefault(key, []).append(value)
    layout = {}
    for key in ("units", "grids", "series"):
        if key not in notes:
            raise ValueError(f"no '# {key}:' line")
        layout[key] = notes[key].pop(0)
    units = layout["units"].split(",")
    grids = {k: _floats(v) for k, v in json.loads(layout["grids"]).items()}
    rows = [r for r in csv.reader(line for line in lines[1:] if not line.startswith("#")) if r]
    table = np.array([[float(c) if c else np.nan for c in r] for r in rows], dtype=float)
    table = table.reshape(len(rows), len(header))
    times = table[:, 0]
    series, col = [], 1
    for name, grid, kind, width in json.loads(layout["series"]):
        n = len(grids[grid]) - (kind == "interval")
        at = _csv_rows(times, grids[grid])[:n]
        block = table[np.ix_(at, np.arange(col, col + width))]
        cols, unit = header[col : col + width], units[col : col + width]
        series.append(_series(name, block, cols, unit, grid))
        col += width
    meta = {}
    for key, values in notes.items():
        for value in values:
            try:
                meta[key] = json.loads(value)
            except ValueError:  # a note in words, not a metadata entry
                continue
    return Trajectories(grids, tuple(series), meta)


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
    "load",
    "save",
    "state_series",
]
