"""Size limits: how large a robot description or a transcribed OCP arm_sqp agrees to build.

Sizes are estimated before anything is built, and a problem beyond a limit is refused with a
message that says how large it would be.  The defaults and why:

========== ============ ====================================================================
limit      default      reason (measured on the 2-core development machine)
========== ============ ====================================================================
urdf_bytes 10,000,000   a URDF is text; meshes live in other files.  Checked before parsing.
links      2,000        Pinocchio's URDF build grows quadratically in the number of links
                        (4,000 fixed links: 0.3 s; 147,000: 456 s and 871 MB)
dof        12           moving joints after locking.  Arms supported here have 2-7; a
                        20-joint chain's first QP did not converge in 10,000 ADMM
                        iterations (7 s per QP), so larger arms are not a supported use
variables  200,000      decision variables ``N (nx + nu) + nx`` of the transcription, about
                        4.5 kB of memory each (traced: 2-link arm, N = 2,000 and 8,000),
                        so about 1 GB at the limit; ``--dt 1e-6`` on a 3 s problem asks
                        for 18,000,004 variables (about 80 GB)
sweep_runs 100,000      runs in a sweep's plan (grid points x runs per point).  Every planned
                        configuration is validated before anything runs, about 0.7 ms and
                        0.4 kB each, so 70 s and 40 MB at the limit; the runs themselves
                        take 0.2-2 s each per worker, hours to days at the limit
samples    1,000,000    states a terminal-region certificate checks at once (``arm-sqp
                        terminal --samples``): about 50 B per state dimension each (traced:
                        250 B on the two-link arm, 610 B on the UR5), so 0.6 GB for the
                        UR5 at the limit
========== ============ ====================================================================

Raise a limit for one block of code with :func:`size_limits`, or for a process (the command
line) with the environment variables ``ARM_SQP_MAX_URDF_BYTES``, ``ARM_SQP_MAX_LINKS``,
``ARM_SQP_MAX_DOF``, ``ARM_SQP_MAX_VARIABLES``, ``ARM_SQP_MAX_SWEEP_RUNS`` and
``ARM_SQP_MAX_SAMPLES``.  :func:`size_limits` wins over the
environment, which wins over the defaults.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from collections.abc import Iterator
from dataclasses import dataclass, fields, replace

from .errors import InputError

BYTES_PER_VARIABLE = 4500
"""Memory per decision variable of a solve [B] (traced peak over variables, 2-link arm)."""


@dataclass(frozen=True)
class SizeLimits:
    """Largest problems arm_sqp builds (see the module docstring for the defaults).

    Attributes
    ----------
    urdf_bytes : int
        Size of a URDF file [B].
    links : int
        ``<link>`` elements of a URDF.
    dof : int
        Moving joints of an arm after locking.
    variables : int
        Decision variables of a transcribed OCP.
    sweep_runs : int
        Runs in the plan of a sweep.
    samples : int
        States checked at once by a terminal-region certificate.
    """

    urdf_bytes: int = 10_000_000
    links: int = 2_000
    dof: int = 12
    variables: int = 200_000
    sweep_runs: int = 100_000
    samples: int = 1_000_000

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"size limit {f.name} must be a positive integer, got {value!r}")


DEFAULT_LIMITS = SizeLimits()
ENVIRONMENT = {
    "urdf_bytes": "ARM_SQP_MAX_URDF_BYTES",
    "links": "ARM_SQP_MAX_LINKS",
    "dof": "ARM_SQP_MAX_DOF",
    "variables": "ARM_SQP_MAX_VARIABLES",
    "sweep_runs": "ARM_SQP_MAX_SWEEP_RUNS",
    "samples": "ARM_SQP_MAX_SAMPLES",
}
"""Environment variable that overrides each limit."""

_OVERRIDES: contextvars.ContextVar[dict | None] = contextvars.ContextVar(
    "arm_sqp_limits", default=None
)


def current_limits() -> SizeLimits:
    """The limits in force: defaults, then the environment, then :func:`size_limits`."""
    values = {}
    for key, var in ENVIRONMENT.items():
        text = os.environ.get(var)
        if text is None:
            continue
        try:
            values[key] = int(float(text))
        except (ValueError, OverflowError):
            raise InputError(f"{var}={text!r} is not a number (a size limit)") from None
        if values[key] != float(text):
            raise InputError(f"{var}={text!r} is not an integer (a size limit)")
    values.update(_OVERRIDES.get() or {})
    return replace(DEFAULT_LIMITS, **values)


@contextlib.contextmanager
def size_limits(**changes: int) -> Iterator[SizeLimits]:
    """Raise (or lower) limits inside a ``with`` block: ``with size_limits(dof=20): ...``."""
    unknown = sorted(set(changes) - set(ENVIRONMENT))
    if unknown:
        raise InputError(f"unknown size limits {unknown}; known: {sorted(ENVIRONMENT)}")
    replace(DEFAULT_LIMITS, **changes)  # validates the values
    token = _OVERRIDES.set({**(_OVERRIDES.get() or {}), **changes})
    try:
        yield current_limits()
    finally:
        _OVERRIDES.reset(token)


def how_to_raise(key: str) -> str:
    """The sentence every refusal ends with."""
    return f"raise it with {ENVIRONMENT[key]}=... or arm_sqp.limits.size_limits({key}=...)"


def check_count(key: str, count: int, what: str) -> None:
    """Refuse ``count`` above the limit ``key`` (``sweep_runs``, ``samples``) before anything
    of that size is allocated; ``what`` says what is counted, e.g. ``"a plan of 10 x 10"``."""
    limit = getattr(current_limits(), key)
    if count > limit:
        unit = {"sweep_runs": "runs", "samples": "samples"}.get(key, key)
        raise InputError(
            f"{what} has {count:,} {unit}; the limit is {limit:,} ({how_to_raise(key)})"
        )


def transcription_size(
    nx: int, nu: int, N: int, *, free_time: bool, terminal_constraint: bool
) -> dict[str, int]:
    """Size of the multiple-shooting transcription (before building it).

    Returns ``variables`` (``N (nx + [1] + nu) + nx + [1]``), ``constraints`` (equality rows)
    and ``bytes`` (memory of a solve, :data:`BYTES_PER_VARIABLE` per variable).
    """
    na = nx + (1 if free_time else 0)
    variables = N * (na + nu) + na
    constraints = nx + N * na + (nx if terminal_constraint else 0)
    return {"variables": variables, "constraints": constraints,
            "bytes": variables * BYTES_PER_VARIABLE}  # fmt: skip


def format_bytes(n: float) -> str:
    """``"52.4 MB"``-style size (decimal units)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} B"
