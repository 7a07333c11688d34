"""The OCP with certified terminal ingredients (issue 13): the terminal-region row, its
derivatives, and the solve against an independent CasADi+IPOPT transcription."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from arm_sqp import InputError, LagrangianArm, ProblemError, make_ocp
from arm_sqp.mpc.stability import terminal_region_ocp
from arm_sqp.ocp import MultipleShooting, TerminalRegion
from arm_sqp.ocp.terminal import terminal_ingredients
from arm_sqp.sqp import SQPSolver
from casadi_peer import EXACT_PARAMS, closed_form_dynamics, make_step
from fd import central_difference

N = 50


@pytest.fixture(scope="module")
def setup():
    model = LagrangianArm.exact()
    base = make_ocp("terminal-penalty", model, dynamics="interpreted")
    ing = terminal_ingredients(base, samples=2000)
    ocp = terminal_region_ocp(model, ing, N=N, dynamics="interpreted")
    return model, ing, ocp


def test_terminal_row_derivatives(setup):
    _, ing, ocp = setup
    term = TerminalRegion(ing.P, ing.alpha).bind(ocp.term_context())
    ctx = ocp.term_context()
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1e-1, 1.0):
        x = ing.x_goal + scale * rng.standard_normal(4)
        J = term.jacobian(ctx, x[None])[0]
        fd = central_difference(lambda w: term.value(ctx, w[None])[0], x, eps=1e-7)
        assert np.allclose(J, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
        H = term.hessian(ctx, x)[0]
        fdH = central_difference(lambda w: term.jacobian(ctx, w[None])[0, 0], x, eps=1e-7)
        assert np.allclose(H, fdH, rtol=1e-5, atol=1e-5 * np.abs(fdH).max())
        assert np.linalg.eigvalsh(H).min() >= -1e-9 * np.abs(H).max()  # convex row
    # the row is zero exactly on the level set e'Pe = alpha
    e = rng.standard_normal(4)
    e *= np.sqrt(ing.alpha / (e @ ing.P @ e))
    assert abs(term.value(ctx, (ing.x_goal + e)[None])[0, 0]) < 1e-12


def test_transcription_rows_against_finite_differences(setup):
    _, _, ocp = setup
    ms = MultipleShooting(ocp)
    z = ms.initial_guess() + 1e-3 * np.random.default_rng(0).standard_normal(ms.nz)
    lin = ms.linearize(z)
    A = ms.A.copy()
    A.data = lin.jac_values
    rows = slice(ms.term_row0, ms.neq)
    fd = central_difference(lambda w: ms.constraints(w)[rows], z, eps=1e-7)
    assert np.allclose(A.toarray()[rows], fd, atol=1e-6 * np.abs(fd).max())
    assert ms.nt == 1 and ms.lb[ms.i_t][0] == 0 and np.isinf(ms.ub[ms.i_t][0])


def _ipopt(ocp, ing, X0, U0) -> tuple[float, np.ndarray]:
    """The same OCP written directly in CasADi (closed-form model of the report)."""
    F = make_step(closed_form_dynamics(EXACT_PARAMS), "rk4", 1)
    X = ca.MX.sym("X", 4, N + 1)
    U = ca.MX.sym("U", 2, N)
    xg = ing.x_goal
    J, g = 0, []
    for k in range(N):
        e, v = X[:, k] - xg, U[:, k] - ing.u_ref
        J += ca.mtimes([e.T, ocp.Q, e]) + ca.mtimes([v.T, ocp.R, v])
        g.append(X[:, k + 1] - F(X[:, k], U[:, k], ocp.h))
    eN = X[:, N] - xg
    J += ca.mtimes([eN.T, ing.P, eN])
    g.append(X[:, 0] - ocp.x0)
    g.append(ca.mtimes([eN.T, ing.P, eN]) - ing.alpha)
    w = ca.veccat(X, U)
    # veccat is column-major: X's columns (the nodes) one after the other, then U's
    lbw = np.concatenate([np.tile(ocp.x_lower, N + 1), np.tile(ocp.u_lower, N)])
    ubw = np.concatenate([np.tile(ocp.x_upper, N + 1), np.tile(ocp.u_upper, N)])
    nlp = {"x": w, "f": J, "g": ca.vertcat(*g)}
    opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-12,
            "ipopt.constr_viol_tol": 1e-12, "ipopt.max_iter": 3000}  # fmt: skip
    S = ca.nlpsol("terminal_peer", "ipopt", nlp, opts)
    ng = 4 * N + 4
    lbg = np.concatenate([np.zeros(ng), [-np.inf]])
    ubg = np.zeros(ng + 1)
    w0 = np.concatenate([X0.reshape(-1), U0.reshape(-1)])
    sol = S(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    assert S.stats()["success"], S.stats()["return_status"]
    wopt = np.asarray(sol["x"]).reshape(-1)
    return float(sol["f"]), wopt[: 4 * (N + 1)].reshape(N + 1, 4)


def test_solve_matches_ipopt(setup):
    _, ing, ocp = setup
    res = SQPSolver(ocp).solve()
    assert res.status == "converged"
    eN = res.X[-1] - ing.x_goal
    assert eN @ ing.P @ eN <= ing.alpha * (1 + 1e-6)
    f_ip, X_ip = _ipopt(ocp, ing, res.X, res.U)  # IPOPT started from our plan's neighbourhood
    assert abs(res.objective - f_ip) <= 1e-6 * abs(f_ip)
    e_ip = X_ip[-1] - ing.x_goal
    assert e_ip @ ing.P @ e_ip <= ing.alpha * (1 + 1e-6)
    again = SQPSolver(ocp).solve()
    assert again.objective == res.objective and np.array_equal(again.X, res.X)


def test_bad_terminal_region_inputs(setup):
    model, ing, _ = setup
    ctx = make_ocp("terminal-penalty", model).term_context()
    with pytest.raises(InputError, match="alpha must be positive"):
        TerminalRegion(ing.P, 0.0).bind(ctx)
    with pytest.raises(InputError, match="positive definite"):
        TerminalRegion(-ing.P, 1.0).bind(ctx)
    with pytest.raises(InputError, match="symmetric"):
        TerminalRegion(np.ones((3, 3)), 1.0).bind(ctx)
    with pytest.raises(ProblemError, match="excludes the goal"):
        make_ocp("terminal-penalty", model,
                 constraints=(TerminalRegion(np.eye(4), 1e-3, x_ref=[0, 0, 0, 0]),))  # fmt: skip
    with pytest.raises(InputError, match="comes from the terminal ingredients"):
        terminal_region_ocp(model, ing, Q=1.0)
