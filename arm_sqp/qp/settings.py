"""Settings of the QP backends as dataclasses: the defaults live here and nowhere else.

:class:`BackendSettings` is what every backend shares (the active-set polish and the stage-wise
path); :class:`OSQPSettings` adds the persistent OSQP backend's own.  A backend is made from
keyword settings (``make_backend("osqp", max_iter=2000, rho=0.1)``): :func:`split_settings`
takes the fields of the backend's dataclass out of them, the rest go to the solver itself.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TypeVar

__all__ = ["BackendSettings", "OSQPSettings", "split_settings"]


@dataclass(frozen=True)
class BackendSettings:
    """What every backend shares: the active-set polish and the stage-wise path.

    Attributes
    ----------
    refine : bool
        Polish every solution on its active set (exact KKT solve).
    warm_polish_steps : int
        Active-set corrections tried from the warm start's active set before running the
        solver at all (0: always run the solver).
    stage_path : bool
        Use the compiled stage-wise (Riccati) polish when the backend's ``setup`` gets a
        stage layout.
    stage_polish_steps : int
        Active-set corrections tried from the warm start on the stage-wise path.
    stage_ipm : bool or "auto"
        When the warm start's active set does not solve the QP, find the active set with the
        interior-point method of :mod:`arm_sqp.qp.stage_ipm` on the Riccati before running the
        backend's own solver (which then runs only if that fails).  ``"auto"``: for
        free-time layouts (bang-bang inputs, where ADMM needs thousands of iterations), not
        for fixed time (whose warm starts mostly succeed).  Used by the OSQP backend; a
        qpsolvers backend is always its named solver.
    """

    refine: bool = True
    warm_polish_steps: int = 6
    stage_path: bool = True
    stage_polish_steps: int = 40
    stage_ipm: bool | str = "auto"

    def __post_init__(self) -> None:
        if self.stage_ipm not in (True, False, "auto"):
            raise ValueError(f"stage_ipm must be True, False or 'auto', got {self.stage_ipm!r}")


@dataclass(frozen=True)
class OSQPSettings(BackendSettings):
    """Settings of the persistent OSQP backend (:class:`arm_sqp.qp.osqp_backend.OSQPBackend`),
    besides those of :class:`BackendSettings`.

    Attributes
    ----------
    eps_abs, eps_rel : float
        ADMM tolerances (the polish, not ADMM, provides the final accuracy).
    max_iter : int
        ADMM iterations per solve at most, over all chunks.
    first_chunk : int
        ADMM iterations before the first polish attempt; chunks then double.
    ipm_fallback_iter : int
        ADMM iterations at most when the stage-wise interior point ran and failed on the QP.
        It fails mostly on infeasible QPs, whose certificate ADMM needed up to 7000
        iterations for (about 0.2 s at N = 100); the SQP treats ``max_iter`` as it treats
        ``infeasible`` (the elastic step), so the budget only bounds that cost.
    fallback_solver : str
        The qpsolvers solver asked (once per solve) about a QP that the stage-wise interior
        point failed on, or that ``fallback_after`` ADMM iterations did not solve (mostly
        an infeasible QP, whose ADMM certificate takes thousands of iterations): its
        ``infeasible`` is the result, its solution is polished on the active set; ADMM runs
        on only when it fails too (``""``: ADMM alone).  On the 118 QPs whose interior point
        failed in 60 energy-time (22) solves from poor guesses, ADMM (55 ms median) had
        certified 44 infeasible and stopped at its budget on 71, 68 of which PIQP (8 ms)
        and Clarabel both call infeasible and 3 of which both solve; PIQP failed on one
        (Clarabel: infeasible).  On the 35 QPs that took ADMM 1000 iterations or more in 50
        (12) and 50 (16) tasks, PIQP (4 ms median, ADMM 100 ms) and Clarabel agreed on all:
        17 infeasible, 3 solved, 15 failed by both (ADMM ``max_iter``).
    fallback_after : int
        ADMM iterations after which ``fallback_solver`` is asked, where there is no
        interior point (fixed time, the general path); counted at the end of a chunk
        (100 + 200 + 400 = 700 by default).
    """

    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 10000
    first_chunk: int = 100
    ipm_fallback_iter: int = 2000
    fallback_solver: str = "piqp"
    fallback_after: int = 700


S = TypeVar("S", bound=BackendSettings)


def split_settings(cls: type[S], settings: dict) -> tuple[S, dict]:
    """``(cls(**known), rest)``: the fields of the dataclass ``cls`` taken out of the keyword
    ``settings`` (a :class:`BackendSettings` instance passed as ``settings["settings"]`` is
    the base they update), and the remaining keywords, which are the solver's own."""
    settings = dict(settings)
    base = settings.pop("settings", None) or cls()
    if not isinstance(base, cls):
        raise TypeError(f"settings must be a {cls.__name__}, got {type(base).__name__}")
    names = {f.name for f in fields(cls)}
    known = {k: settings.pop(k) for k in list(settings) if k in names}
    values = {f.name: getattr(base, f.name) for f in fields(cls)} | known
    return cls(**values), settings
