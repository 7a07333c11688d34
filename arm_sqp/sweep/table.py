"""The results of a sweep on disk: a CSV journal, a Parquet table, the spec they belong to.

``runs.csv`` gets one line per finished run, flushed at once (floats written by ``repr``, so
they read back bit for bit); it is what ``--resume`` reads.  ``runs.parquet`` is rewritten
atomically (temporary file, then rename) from all finished rows at most every
:data:`PARQUET_EVERY` seconds and at the end.  ``sweep.json`` holds the spec and its
fingerprint: a resumed sweep must have the same.  A line cut short by a kill is dropped on
resume (and its run redone); a finished run is never run twice nor lost.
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
    if kind == "float":
        return float(text)
    if kind == "int":
        return int(text)
    if kind == "bool":
        return text == "True"
    return text


def refuse_existing(directory: str | Path) -> None:
    """A new sweep must not write over an earlier one (``--resume`` continues it)."""
    d = Path(directory)
    if (d / CSV_NAME).exists() or (d / META_NAME).exists():
        raise InputError(
            f"{d} already holds a sweep: add --resume to continue it, or choose another --out"
        )


class ResultTable:
    """Finished rows of one sweep, kept on disk as they arrive.

    Parameters
    ----------
    directory : output folder (created).
    types : column name -> "float" | "int" | "bool" | "str", in column order.
    meta : JSON-ready description of the sweep; its ``fingerprint`` must match on resume.
    resume : continue the sweep in ``directory`` (else the folder must not hold one).
    """

    def __init__(self, directory: str | Path, types: dict, meta: dict, resume: bool) -> None:
        self.dir = Path(directory)
        self.types = dict(types)
        self.columns = list(types)
        self.csv_path = self.dir / CSV_NAME
        self.parquet_path = self.dir / PARQUET_NAME
        self.meta_path = self.dir / META_NAME
        self.rows: dict[int, dict] = {}
        self._last_parquet = -math.inf
        if resume:
            self._resume(meta)
        else:
            refuse_existing(self.dir)
            self.dir.mkdir(parents=True, exist_ok=True)
            self.meta_path.write_text(json.dumps(meta, indent=1))
            with self.csv_path.open("w", newline="") as f:
                csv.writer(f).writerow(self.columns)
        self._file = self.csv_path.open("a", newline="")
        self._writer = csv.writer(self._file)

    def _resume(self, meta: dict) -> None:
        if not self.meta_path.exists() or not self.csv_path.exists():
            raise InputError(f"nothing to resume in {self.dir}: no {META_NAME} and {CSV_NAME}")
        old = json.loads(self.meta_path.read_text())
        if old.get("fingerprint") != meta.get("fingerprint"):
            raise InputError(
                f"{self.dir} holds a different sweep (spec {old.get('fingerprint')} here, "
                f"{meta.get('fingerprint')} now): resume with the same spec and options"
            )
        raw = self.csv_path.read_bytes()
        keep = raw[: raw.rfind(b"\n") + 1]  # a line cut short by a kill is dropped
        lines = keep.decode().splitlines()
        if not lines or next(csv.reader([lines[0]])) != self.columns:
            raise InputError(f"{self.csv_path} does not have this sweep's columns")
        good = [lines[0]]
        for line in lines[1:]:
            cells = next(csv.reader([line]), [])
            if len(cells) != len(self.columns):
                continue
            row = {c: _parse(v, self.types[c]) for c, v in zip(self.columns, cells, strict=True)}
            if row["run"] not in self.rows:
                self.rows[row["run"]] = row
                good.append(line)
        if len(good) - 1 != len(lines) - 1 or len(keep) != len(raw):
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
        """Final Parquet; returns the DataFrame."""
        self._file.close()
        self.write_parquet()
        return self.frame()
