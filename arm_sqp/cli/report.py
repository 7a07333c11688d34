"""Results as text and JSON: strict JSON lines, plain tables, one row per solve."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

import numpy as np

from . import args as cli_args


# -- output helpers ---------------------------------------------------------------------------
def jsonable(value):
    """numpy scalars and arrays -> Python; non-finite floats -> None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return cli_args._jsonable(value)


def json_line(obj: dict) -> str:
    """One line of strict JSON (no NaN or infinity)."""
    return json.dumps(jsonable(obj), allow_nan=False)


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain text table: the first column left-aligned, the others right-aligned."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]

    def line(row) -> str:
        cells = [
            str(c).ljust(w) if i == 0 else str(c).rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(r) for r in rows)])


def result_row(label: str, res, x_goal: np.ndarray) -> list[str]:
    """Table row: label, status, iterations, objective, t_f [s], terminal error, solve [ms]."""
    err = float(np.linalg.norm(res.X[-1] - x_goal))
    return [
        label,
        res.status,
        str(res.iterations),
        f"{res.objective:.8g}",
        f"{res.t_final:.4f}",
        f"{err:.2e}",
        f"{1e3 * res.timings['total']:.1f}",
    ]


RESULT_HEADER = ("run", "status", "iter", "objective", "t_f [s]", "|x_N - x_g|", "solve [ms]")


def _fail_line(what: str, res) -> None:
    print(f"arm-sqp: {what} did not converge: {res.status}: {res.message}", file=sys.stderr)
