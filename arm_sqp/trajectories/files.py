"""Trajectories as files: ``.npz``, ``.csv`` or ``.json``.

:func:`save` writes a :class:`~arm_sqp.trajectories.series.Trajectories`, :func:`load` reads
any of the three files back into the same structure (``load(path)["X"].values``);
``docs/trajectories.md`` shows how to read the files with numpy or pandas alone.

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
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .series import Series, Trajectories

SAVE_FORMATS = (".npz", ".csv", ".json")
"""File extensions :func:`save` understands."""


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
