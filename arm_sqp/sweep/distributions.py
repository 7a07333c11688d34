"""Distributions of swept inputs, and the small expression syntax that writes them.

::

    uniform(lo, hi)     loguniform(lo, hi)    normal(mean, std)    integers(lo, hi)  (inclusive)
    grid(v1, v2, ...)   linspace(lo, hi, n)   choice(v1, v2, ...)  a plain value (fixed)

A spec file may also write a distribution as a one-entry table, ``{uniform = [0.8, 1.2]}``.
Numbers may use ``pi`` and ``+ - * /`` (:func:`arm_sqp.expressions.parse_number`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..limits import current_limits, how_to_raise


@dataclass(frozen=True)
class Distribution:
    """One swept input: ``kind`` and its arguments (see the module docstring).

    Attributes
    ----------
    kind : str
        ``uniform``, ``loguniform``, ``normal``, ``integers``, ``choice`` (random) or ``grid``
        (a grid of values; ``linspace`` becomes a grid).
    args : tuple
        The arguments as given (values of a grid or choice; bounds or moments otherwise).
    """

    kind: str
    args: tuple

    KINDS = ("uniform", "loguniform", "normal", "integers", "choice", "grid", "linspace")

    def __post_init__(self) -> None:
        k, a = self.kind, self.args
        if k not in self.KINDS:
            raise InputError(f"unknown distribution {k!r}; choose one of {', '.join(self.KINDS)}")
        if k in ("grid", "choice"):
            if not a:
                raise InputError(f"{k}() needs at least one value (empty range)")
            return
        if k == "linspace":
            if len(a) != 3 or not is_count(a[2]):
                raise InputError(f"linspace(lo, hi, n) needs n >= 1, got linspace{a}")
            lo, hi, n = _num(a[0]), _num(a[1]), int(a[2])
            limit = current_limits().sweep_runs
            if n > limit:  # before the grid is allocated
                raise InputError(
                    f"linspace({lo:g}, {hi:g}, {n:g}) has {n:,} points, more than a plan may "
                    f"have runs: the limit is {limit:,} ({how_to_raise('sweep_runs')})"
                )
            grid = tuple(float(v) for v in np.linspace(lo, hi, n))
            object.__setattr__(self, "kind", "grid")
            object.__setattr__(self, "args", grid)
            return
        if len(a) != 2:
            raise InputError(f"{k}() takes two numbers, got {k}{a}")
        lo, hi = _num(a[0]), _num(a[1])
        if k == "normal":
            if hi < 0:
                raise InputError(f"normal(mean, std) needs std >= 0, got std {hi:g}")
        elif k == "integers":
            if int(lo) != lo or int(hi) != hi or hi < lo:
                raise InputError(f"integers(lo, hi) needs integers lo <= hi, got {k}{a}")
        elif not lo < hi:
            raise InputError(f"{k}(lo, hi) needs lo < hi, got an empty range [{lo:g}, {hi:g}]")
        elif k == "loguniform" and lo <= 0:
            raise InputError(f"loguniform(lo, hi) needs 0 < lo, got {lo:g}")

    @property
    def random(self) -> bool:
        return self.kind != "grid"

    def draw(self, rng: np.random.Generator, n: int) -> list:
        """``n`` values (Python scalars)."""
        k, a = self.kind, self.args
        if k == "uniform":
            out = rng.uniform(a[0], a[1], n)
        elif k == "loguniform":
            out = np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), n))
        elif k == "normal":
            out = rng.normal(a[0], a[1], n)
        elif k == "integers":
            return [int(v) for v in rng.integers(int(a[0]), int(a[1]), n, endpoint=True)]
        elif k == "choice":
            return [a[i] for i in rng.integers(0, len(a), n)]
        else:
            raise AssertionError("a grid is not drawn")
        return [float(v) for v in out]

    def support(self) -> tuple[float, float] | None:
        """``(lo, hi)`` of the values it can produce (None for non-numeric choices)."""
        k, a = self.kind, self.args
        if k == "normal":
            return (a[0], a[0]) if a[1] == 0 else (-math.inf, math.inf)
        if k in ("grid", "choice"):
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in a):
                return None
            return (min(a), max(a))
        return (float(a[0]), float(a[1]))

    def text(self) -> str:
        return f"{self.kind}({', '.join(_fmt(v) for v in self.args)})"


def is_count(value) -> bool:
    """Whether ``value`` is a whole number >= 1 (an int, or a float such as ``1e3``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isfinite(value) and value >= 1 and int(value) == value


def _num(value) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{value!r} is not a number") from None
    if not math.isfinite(out):
        raise InputError(f"{value!r} is not a finite number")
    return out


def _fmt(value) -> str:
    return repr(value) if isinstance(value, str) else f"{value!r}"


def _literal(text: str):
    """A value of the expression syntax: number (``pi`` allowed), true/false, or a string."""
    from ..expressions import parse_number

    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    if re.fullmatch(r"[+-]?\d+", t):
        return int(t)
    try:
        return parse_number(t)
    except ValueError:
        return t


def parse_distribution(value: Any) -> Distribution | Any:
    """A :class:`Distribution` from ``"uniform(0.8, 1.2)"`` or ``{"uniform": [0.8, 1.2]}``;
    any other value is returned as a fixed value."""
    if isinstance(value, dict):
        if len(value) != 1:
            raise InputError(f"a distribution is one {{kind = [args]}} table, got {value!r}")
        ((kind, args),) = value.items()
        args = args if isinstance(args, (list, tuple)) else [args]
        return Distribution(str(kind), tuple(args))
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([a-z]+)\s*\((.*)\)\s*", value)
        if m:
            inner = m.group(2).strip()
            args = tuple(_literal(p) for p in inner.split(",")) if inner else ()
            return Distribution(m.group(1), args)
        return _literal(value)
    return value
