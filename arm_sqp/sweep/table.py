"""The results of a sweep on disk: a CSV journal, a Parquet table, the spec they belong to.

``runs.csv`` gets one line per finished run, flushed at once (floats written by ``repr``, so
they read back bit for bit); it is what ``--resume`` reads.  ``runs.parquet`` is rewritten
atomically (temporary file, then rename) from all finished rows at most every
:data:`PARQUET_EVERY` seconds and at the end.  ``sweep.json`` holds the spec and its
fingerprint: a resumed sweep must have the same.  A line cut short by a kill is dropped on
resume (and its run redone); a finished run is never run twice nor lost.  Any other line that
is not one of this sweep's rows (a cell that does not read back, a run number outside the
plan, inputs that are not its run's) stops the resume with one line naming it; a run recorded
twice is kept once, the first time.  One process at a time writes into a folder
(:class:`SweepLock`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from pathlib import Path

from ..errors import InputError

PARQUET_EVERY = 2.0
"""Seconds between rewrites of ``runs.parquet`` while runs finish."""
CSV_NAME, PARQUET_NAME, META_NAME = "runs.csv", "runs.parquet", "sweep.json"
LOCK_NAME = ".sweep.lock"
METRIC_TYPES = {
    "status": "str",
    "converged": "bool",
    "convergence_time_s": "float",
    "converged_true": "bool",
    "convergence_time_true_s": "float",
    "converged_measured": "bool",
    "convergence_time_measured_s": "float",
    "final_error_true": "float",
    "final_error_measured": "float",
    "max_violation": "float",
    "saturation_fraction": "float",
    "fallbacks": "int",
    "deadline_misses": "int",
    "samples_run": "int",
    "rti_median_ms": "float",
    "rti_p99_ms": "float",
    "error": "str",
    "wall_s": "float",
}


def value_type(values) -> str:
    """Column type of a swept input from its planned values."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    return "str"


def _cell(value, kind: str) -> str:
    if kind == "float":
        return repr(float(value))
    if kind == "int":
        return str(int(value))
    if kind == "bool":
        return "True" if value else "False"
    return str(value)


def _parse(text: str, kind: str):
    """A cell as :func:`_cell` wrote it (ValueError for anything else)."""
    if kind == "float":
        return float(text)
    if kind == "int":
        return int(text)
    if kind == "bool":
        if text not in ("True", "False"):
            raise ValueError(text)
        return text == "True"
    return text


_REPAIR = "repair or delete that line, then resume"


def refuse_existing(directory: str | Path) -> None:
    """A new sweep must not write over an earlier one (``--resume`` continues it)."""
    d = Path(directory)
    if (d / CSV_NAME).exists() or (d / META_NAME).exists():
        raise InputError(
            f"{d} already holds a sweep: add --resume to continue it, or choose another --out"
        )


class SweepLock:
    """One writer per sweep folder: an exclusive lock on ``<directory>/.sweep.lock``.

    The lock is the operating system's (``flock``, or ``msvcrt.locking`` on Windows), held by
    an open file: it is released by :meth:`release` and also when the process ends, however
    it ends (a killed sweep never leaves a stale lock behind).  The file holds the owner's
    process id, for the refusal's message.
    """

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.path = self.dir / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> SweepLock:
        """Take the lock (the folder is created); InputError when another process holds it."""
        self.dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            _lock(fd)
        except OSError:
            owner = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise InputError(
                f"{self.dir} is in use by another arm-sqp sweep (process {owner}): wait for it "
                "to end, or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the file releases the lock
            self._fd = None

    def __enter__(self) -> SweepLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _lock(fd: int) -> None:
    """Lock ``fd`` exclusively without waiting (OSError when it is held elsewhere)."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        return
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


class ResultTable:
    """Finished rows of one sweep, kept on disk as they arrive.

    The folder is locked (:class:`SweepLock`) from the start until :meth:`close`: a second
    process that would write into it is refused.

    Parameters
    ----------
    directory : output folder (created).
    types : column name -> "float" | "int" | "bool" | "str", in column order.
    meta : JSON-ready description of the sweep; its ``fingerprint`` must match on resume, its
        ``runs`` (the plan's size) bounds the run numbers of the journal.
    resume : continue the sweep in ``directory`` (else the folder must not hold one).
    plan : the planned runs (``run``, ``values``): on resume each journal row's swept inputs
        must be its run's.
    """

    def __init__(
        self, directory: str | Path, types: dict, meta: dict, resume: bool, plan=None
    ) -> None:
        self.dir = Path(directory)
        self.types = dict(types)
        self.columns = list(types)
        self.csv_path = self.dir / CSV_NAME
        self.parquet_path = self.dir / PARQUET_NAME
        self.meta_path = self.dir / META_NAME
        self.rows: dict[int, dict] = {}
        self._last_parquet = -math.inf
        if resume and not (self.meta_path.exists() and self.csv_path.exists()):
            raise InputError(f"nothing to resume in {self.dir}: no {META_NAME} and {CSV_NAME}")
        if not resume:
            refuse_existing(self.dir)  # before the folder is created for the lock
        self._lock = SweepLock(self.dir).acquire()
        try:
            if resume:
                self._resume(meta, plan)
            else:
                refuse_existing(self.dir)  # again, now that no other writer can start
                self.meta_path.write_text(json.dumps(meta, indent=1))
                with self.csv_path.open("w", newline="") as f:
                    csv.writer(f).writerow(self.columns)
            self._file = self.csv_path.open("a", newline="")
        except BaseException:
            self._lock.release()
            raise
        self._writer = csv.writer(self._file)

    def _resume(self, meta: dict, plan) -> None:
        try:
            old = json.loads(self.meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read {self.meta_path}: {exc}") from None
        if not isinstance(old, dict) or old.get("fingerprint") != meta.get("fingerprint"):
            here = old.get("fingerprint") if isinstance(old, dict) else None
            raise InputError(
                f"{self.dir} holds a different sweep (spec {here} here, "
                f"{meta.get('fingerprint')} now): resume with the same spec and options"
            )
        n_runs = meta.get("runs")
        planned = {r.run: r.values for r in plan} if plan is not None else None
        raw = self.csv_path.read_bytes()
        keep = raw[: raw.rfind(b"\n") + 1]  # a line cut short by a kill is dropped
        try:
            lines = keep.decode().splitlines()
        except UnicodeDecodeError:
            raise InputError(f"{self.csv_path} is not a text file (UTF-8)") from None
        if not lines or next(csv.reader([lines[0]])) != self.columns:
            raise InputError(f"{self.csv_path} does not have this sweep's columns")
        good = [lines[0]]
        for number, line in enumerate(lines[1:], start=2):
            where = f"{self.csv_path} line {number}"
            cells = next(csv.reader([line]), [])
            if len(cells) != len(self.columns):
                raise InputError(
                    f"{where} has {len(cells)} cells where the sweep has {len(self.columns)} "
                    f"columns: {_REPAIR}"
                )
            row = {}
            for c, v in zip(self.columns, cells, strict=True):
                try:
                    row[c] = _parse(v, self.types[c])
                except ValueError:
                    kind = self.types[c]
                    raise InputError(
                        f"{where}, column {c}: {v!r} is not a{'n' if kind == 'int' else ''} "
                        f"{kind}: {_REPAIR}"
                    ) from None
            run = row["run"]
            if n_runs is not None and not 0 <= run < n_runs:
                raise InputError(
                    f"{where}: run {run} is not in this sweep's plan (runs 0..{n_runs - 1}): "
                    f"{_REPAIR}"
                )
            written = dict(zip(self.columns, cells, strict=True))
            if planned is not None and any(
                written[k] != _cell(v, self.types[k]) for k, v in planned.get(run, {}).items()
            ):
                shown = ", ".join(f"{k} = {row[k]!r}" for k in planned[run])
                raise InputError(
                    f"{where}: the inputs of run {run} ({shown}) are not the plan's: {_REPAIR}"
                )
            if run not in self.rows:  # a run recorded twice is kept once, the first time
                self.rows[run] = row
                good.append(line)
        if len(good) != len(lines) or len(keep) != len(raw):
            tmp = self.csv_path.with_suffix(".tmp")
            tmp.write_text("".join(f"{g}\n" for g in good))
            os.replace(tmp, self.csv_path)

    @property
    def done(self) -> set[int]:
        return set(self.rows)

    def add(self, row: dict) -> None:
        """Record one finished run (a run already recorded is ignored)."""
        if row["run"] in self.rows:
            return
        self.rows[row["run"]] = row
        self._writer.writerow([_cell(row[c], self.types[c]) for c in self.columns])
        self._file.flush()
        if time.monotonic() - self._last_parquet > PARQUET_EVERY:
            self.write_parquet()

    def frame(self):
        """All finished rows as a pandas DataFrame, sorted by run."""
        import pandas as pd

        rows = [self.rows[k] for k in sorted(self.rows)]
        df = pd.DataFrame(rows, columns=self.columns)
        for c, kind in self.types.items():
            df[c] = df[c].astype(
                {"float": "float64", "int": "int64", "bool": "bool"}.get(kind, "object")
            )
        return df

    def write_parquet(self) -> Path:
        buf = io.BytesIO()
        self.frame().to_parquet(buf, index=False)
        tmp = self.parquet_path.with_suffix(".parquet.tmp")
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, self.parquet_path)
        self._last_parquet = time.monotonic()
        return self.parquet_path

    def close(self):
        """Final Parquet and the lock released; returns the DataFrame."""
        try:
            self._file.close()
            self.write_parquet()
            return self.frame()
        finally:
            self._lock.release()
