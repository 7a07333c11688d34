"""The one result type of every QP backend (:class:`QPResult`) and its statuses."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

QP_STATUSES = ("solved", "inaccurate", "infeasible", "max_iter", "failed")


def exception_text(exc: BaseException, limit: int = 300) -> str:
    """``"Type: first line of the message"``, at most ``limit`` characters."""
    text = str(exc).strip().splitlines()
    line = f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
    return line if len(line) <= limit else line[: limit - 3] + "..."


@dataclass
class QPResult:
    """How one QP solve ended, the same fields whichever backend solved it.

    Attributes
    ----------
    status : str
        One of :data:`QP_STATUSES`: ``solved``, ``inaccurate``, ``infeasible``, ``max_iter``,
        ``failed``.
    x, y_eq, y_box : arrays
        Primal solution and multipliers (``None`` when the backend returned none; a
        ``solved`` result always has an ``x``).
    iterations : int
        Backend iterations (ADMM or interior-point), 0 when the backend does not say.
    solve_time_s : float
        Wall time of the solve, polishing included [s].
    info : dict
        Backend details (``refined``: polished to an exact KKT point; ``warnings``: what the
        backend warned).
    message : str
        Why the solve did not end ``solved``: the backend's own error or what stopped it;
        ``""`` when solved.
    path : str
        What solved it: ``"riccati"`` (the stage-wise path alone), ``"band-lu"`` (the band-LU
        polish alone), or the backend's name with the polish that finished its iterate
        (``"osqp+riccati"``, ``"piqp+band-lu"``, plain ``"osqp"``).
    fallback_reason : str
        Why the stage-wise path did not solve it alone (``""`` when it did).
    error : str
        The error that ended the solve, when one did: the backend's exception (type and
        first line) or the data it refused (``"non-finite QP data"``); ``""`` otherwise.

    :attr:`found` says whether the backend returned a point at all, :attr:`ok` whether it may
    be used: ``max_iter`` and ``inaccurate`` results carry an ``x`` that solves the QP to no
    known accuracy, so the SQP stops on them and the RTI controller falls back (and says so)
    instead of applying them.
    """

    status: str
    x: np.ndarray | None
    y_eq: np.ndarray | None
    y_box: np.ndarray | None
    iterations: int = 0
    solve_time_s: float = 0.0
    info: dict = field(default_factory=dict)
    message: str = ""
    path: str = ""
    fallback_reason: str = ""
    error: str = ""

    def __post_init__(self) -> None:
        if self.status not in QP_STATUSES:
            raise ValueError(f"QP status must be one of {QP_STATUSES}, got {self.status!r}")
        if self.status == "solved" and self.x is None:
            raise ValueError("a solved QP result needs its x")

    @classmethod
    def failure(
        cls, status: str, message: str, t0: float, *, error: str = "", iterations: int = 0, **info
    ) -> QPResult:
        """A result without a point (``infeasible`` or ``failed``), timed from ``t0``
        (``time.perf_counter()`` at the start of the solve)."""
        dt = time.perf_counter() - t0
        return cls(status, None, None, None, iterations, dt, info, message, error=error)

    @property
    def found(self) -> bool:
        """Whether the backend returned a point (``x``), usable or not (see :attr:`ok`)."""
        return self.x is not None

    @property
    def ok(self) -> bool:
        """Solved, with a finite ``x``: the only result the SQP steps on or the RTI applies.
        (A polished ``x``, ``info["refined"]``, was checked finite by the polish itself.)"""
        if self.status != "solved" or self.x is None:
            return False
        return bool(self.info.get("refined")) or bool(np.all(np.isfinite(self.x)))

    def describe(self) -> str:
        """``status`` and, when there is one, the reason: ``"failed (TypeError: ...)"``."""
        return f"{self.status} ({self.message})" if self.message else self.status


def polished(out, t0: float, how: str, path: str, reason: str) -> QPResult | None:
    """The result of a polish that settled without the solver (``None`` passes through):
    ``out`` is the polish's ``(x, y_eq, y_box, steps)``, ``how`` the ``info`` flag naming the
    polish (``warm_polish``, ``prepared``)."""
    if out is None:
        return None
    x, y_eq, y_box, steps = out
    info = {how: True, "refined": True, "active_set_steps": steps}
    dt = time.perf_counter() - t0
    return QPResult("solved", x, y_eq, y_box, 0, dt, info, path=path, fallback_reason=reason)
