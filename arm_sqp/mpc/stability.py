"""NMPC with certified terminal ingredients (issue 13): the OCP, its shortest horizon, the loop.

The report stabilises its NMPC with ``P = 1e8`` (OCP (16)) or ``x_N = x_g`` (OCP (12)).  With
the ingredients of :mod:`arm_sqp.ocp.terminal` the OCP is the quasi-infinite-horizon scheme of
Chen and Allgöwer: the stage cost of (16), the terminal cost ``V_f = e' P e`` and the terminal
constraint ``x_N in X_f`` (:class:`~arm_sqp.ocp.constraints.TerminalRegion`).

* :func:`terminal_region_ocp` -- that OCP.
* :func:`shortest_horizon` -- the smallest ``N`` whose OCP from ``x0`` is solved with the
  terminal constraint met (bisection over ``N``, each candidate solved by the SQP).
* :func:`run_terminal_loop` -- a closed loop that also records, per sample, the plan's optimal
  cost, ``V_f`` of the state, and whether the plan's terminal constraint holds; and checks the
  decrease and invariance conditions at every sample whose state lies in ``X_f``.
* :func:`qp_condition` -- condition numbers of the QP (its Hessian and its KKT matrix) at a
  point: what ``P = 1e8`` does to it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..ocp.constraints import TerminalRegion
from ..ocp.presets import make_ocp
from ..ocp.terminal import TerminalIngredients, check_decrease
from .closed_loop import ClosedLoopConfig, build_controller, run_closed_loop

TERMINAL_CHOICES = ("penalty", "lqr")
"""``--terminal`` of the command line: the report's ``P = 1e8`` or the certified ingredients."""
DEFAULT_TERMINAL = "penalty"
"""The report's choice stays the default."""

LEVEL_TOL = 1e-6
"""Relative tolerance on ``V_f(x_N) <= alpha`` when a plan's terminal constraint is judged."""


def terminal_fields(ingredients: TerminalIngredients, constraints=()) -> dict:
    """The :class:`~arm_sqp.ocp.OCP` fields that put the certified ingredients into OCP (16):
    ``P`` and the terminal region appended to ``constraints``."""
    ing = ingredients
    if ing.alpha <= 0:
        raise InputError("the ingredients have no terminal region (alpha = 0)")
    region = TerminalRegion(ing.P, ing.alpha, ing.x_goal)
    return {"P": ing.P, "constraints": (*tuple(constraints), region)}


def terminal_region_ocp(model, ingredients: TerminalIngredients, **kw):
    """OCP (16)'s stage cost with ``P`` of the ingredients and ``x_N in X_f``.

    ``kw`` are :class:`~arm_sqp.ocp.OCP` fields (``N``, ``x0``, ``dynamics``, ...); the goal,
    ``Q``, ``R``, ``h`` and the integrator are the ingredients' (a different one would void
    the certificate, so they are refused).
    """
    ing = ingredients
    for key in ("x_goal", "Q", "R", "P", "h", "integrator", "substeps", "u_ref"):
        if key in kw:
            raise InputError(
                f"{key} comes from the terminal ingredients (they were computed for it); "
                "compute new ingredients instead"
            )
    fields = terminal_fields(ing, kw.pop("constraints", ()))
    return make_ocp(
        "terminal-penalty", model, x_goal=ing.x_goal, Q=ing.Q, R=ing.R, h=ing.h,
        integrator=ing.integrator, substeps=ing.substeps, **fields,
        **{"name": "terminal-lqr", **kw},
    )  # fmt: skip


def terminal_level(ingredients: TerminalIngredients, x) -> float:
    """``V_f(x) / alpha`` (<= 1 inside ``X_f``)."""
    return float(ingredients.value(np.asarray(x, dtype=float)) / ingredients.alpha)


@dataclass(frozen=True)
class HorizonSearch:
    """Result of :func:`shortest_horizon`: ``N_min`` and what each tried ``N`` gave."""

    N_min: int | None
    tried: dict[int, tuple[str, float]]
    """``N -> (SQP status, V_f(x_N) / alpha)``."""


def shortest_horizon(
    model, ingredients: TerminalIngredients, x0, N_max: int = 120, max_iter: int = 80, **kw
) -> HorizonSearch:
    """The smallest ``N <= N_max`` whose OCP from ``x0`` converges with ``x_N in X_f``.

    Bisection over ``N`` (feasibility is taken to be monotone in ``N``: a longer horizon can
    wait at the goal); a candidate is feasible when the SQP converges within ``max_iter``
    iterations and the plan's terminal level is at most ``1 + LEVEL_TOL``.  An infeasible
    horizon ends ``infeasible`` or ``max_iter`` (measured on the report's task: the feasible
    horizons converge in about 21 iterations, the infeasible ones run on), so the search
    caps the iterations.  ``kw`` go to :func:`terminal_region_ocp`.
    """
    from ..sqp.options import SQPOptions
    from ..sqp.solver import SQPSolver

    tried: dict[int, tuple[str, float]] = {}

    def feasible(N: int) -> bool:
        ocp = terminal_region_ocp(model, ingredients, N=N, x0=x0, **kw)
        res = SQPSolver(ocp, SQPOptions(max_iter=max_iter)).solve()
        level = terminal_level(ingredients, res.X[-1])
        tried[N] = (res.status, level)
        return res.status == "converged" and level <= 1 + LEVEL_TOL

    if not feasible(N_max):
        return HorizonSearch(None, tried)
    lo, hi = 0, N_max  # lo infeasible (or 0), hi feasible
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return HorizonSearch(hi, tried)


def qp_condition(solver, z=None) -> dict[str, float]:
    """Condition numbers of the scaled QP an :class:`~arm_sqp.sqp.SQPSolver` solves at ``z``
    (default its guess): of its Hessian (``P`` of the QP) and of its KKT matrix
    ``[[P, A'], [A, 0]]`` (2-norm, dense SVD)."""
    ms, sub = solver.ms, solver.subproblem
    z = ms.initial_guess() if z is None else np.asarray(z, dtype=float)
    lin = ms.linearize(z)
    Hs, Hf = lin.hessian
    Px, _, Ax, _ = sub.values(z, lin, (Hs, Hf))
    P = sub._P.copy()
    P.data = Px
    P = (P + sp.triu(P, 1).T).toarray()
    A = sub._A.copy()
    A.data = Ax
    A = A.toarray()
    n, m = P.shape[0], A.shape[0]
    K = np.block([[P, A.T], [A, np.zeros((m, m))]])
    sv = np.linalg.svd(K, compute_uv=False)
    ev = np.abs(np.linalg.eigvalsh(P))
    pos = ev[ev > 1e-300]
    return {
        "kkt": float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        "hessian": float(pos.max() / pos.min()) if pos.size else float("inf"),
        "hessian_max_eigenvalue": float(ev.max()),
        "size": n + m,
    }


def run_terminal_loop(
    config: ClosedLoopConfig,
    plant_model,
    ingredients: TerminalIngredients,
    terminal: str = "lqr",
    controller_model=None,
) -> dict:
    """The closed loop of ``config`` with the certified ingredients (``terminal="lqr"``) or
    the report's ``P = config.P`` (``"penalty"``), with what issue 13 asks to see.

    Returns a dict: ``result`` (the :class:`~arm_sqp.mpc.ClosedLoopResult`), per sample
    ``plan_cost`` (the objective of the plan after the sample's feedback), ``V_f`` (of the
    true state), ``plan_level`` (``V_f(x_N) / alpha`` of the plan; for ``"penalty"`` too, to
    compare), ``qp_feasible`` (every sample's QP, whose linearised terminal row the RTI step
    meets, was solved and applied), ``terminal_feasible`` (every plan's nonlinear ``x_N`` in
    ``X_f`` to :data:`LEVEL_TOL`; an RTI plan is one SQP step from the last, so early plans may
    miss it), ``first_terminal_feasible`` (the first sample from which every plan meets it), and
    ``region_check``: at every sample whose true state lies in ``X_f``, the decrease margin and
    the successor's level under the local law (:func:`~arm_sqp.ocp.terminal.check_decrease`).
    """
    if terminal not in TERMINAL_CHOICES:
        raise InputError(f"terminal must be one of {TERMINAL_CHOICES}, got {terminal!r}")
    ing = ingredients
    overrides = terminal_fields(ing) if terminal == "lqr" else {}
    cfg = replace(config, x_goal=tuple(ing.x_goal), h=ing.h, substeps=ing.substeps)
    ctrl = build_controller(cfg, plant_model, controller_model, overrides)
    ms = ctrl.ms
    costs, levels, qp_ok = [], [], []

    def on_sample(k, feedback, x) -> None:
        costs.append(float(ms.objective(ctrl.z)))
        levels.append(terminal_level(ing, ctrl.z[ms.ix[-1]]))
        qp_ok.append(feedback.qp_status == "solved" and not feedback.fallback)

    res = run_closed_loop(cfg, plant_model, on_sample=on_sample, controller=ctrl)
    X = res.X[: len(costs)]
    inside = ing.inside(X)
    check = check_decrease(ing, ctrl.ocp.model, X[inside], ctrl.ocp.dynamics)
    levels_arr = np.asarray(levels)
    return {
        "result": res,
        "times": res.times[: len(costs)],
        "plan_cost": np.asarray(costs),
        "V_f": ing.value(X) if len(X) else np.zeros(0),
        "plan_level": levels_arr,
        "qp_feasible": bool(all(qp_ok)),
        "terminal_feasible": bool(np.all(levels_arr <= 1 + LEVEL_TOL)),
        "first_terminal_feasible": _first_true(levels_arr <= 1 + LEVEL_TOL),
        "closed_loop_cost": closed_loop_cost(res, ing),
        "region_check": {
            "samples_inside": int(inside.sum()),
            "min_margin": float(check["margin"].min()) if inside.any() else None,
            "max_successor_level": float(check["successor_level"].max()) if inside.any() else None,
            "law_in_bounds": bool(np.all(check["law_in_bounds"])) if inside.any() else None,
        },
    }


def _first_true(flags: np.ndarray) -> int | None:
    """The first index from which every flag holds (``None`` if the last does not)."""
    if not len(flags) or not flags[-1]:
        return None
    bad = np.flatnonzero(~flags)
    return 0 if not bad.size else int(bad[-1] + 1)


def closed_loop_cost(res, ingredients: TerminalIngredients) -> float:
    """``sum_k l(x_k, u_k)`` along the plant's path at the controller's interval (the stage
    cost of the OCP, inputs as applied)."""
    ing = ingredients
    X = res.X_path[:-1]
    U = res.U
    E, V = X - ing.x_goal, U - ing.u_ref
    return float(np.einsum("ni,ij,nj->", E, ing.Q, E) + np.einsum("ni,ij,nj->", V, ing.R, V))


__all__ = [
    "DEFAULT_TERMINAL",
    "LEVEL_TOL",
    "TERMINAL_CHOICES",
    "HorizonSearch",
    "closed_loop_cost",
    "qp_condition",
    "run_terminal_loop",
    "shortest_horizon",
    "terminal_fields",
    "terminal_level",
    "terminal_region_ocp",
]
