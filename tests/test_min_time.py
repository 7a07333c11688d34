"""Minimum-time solves from the default guess (:mod:`arm_sqp.sqp.min_time`) and the QP Hessian
of minimum time (:meth:`arm_sqp.sqp.steps.SQPSteps._hessian`), against IPOPT on tasks of
``benchmarks/bench_random_tasks.py --seed 1`` where each piece made the difference."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.ocp import make_ocp
from arm_sqp.sqp import SQPOptions, SQPSolver
from arm_sqp.sqp.convexify import clip_eigenvalues
from arm_sqp.sqp.min_time import is_min_time, smoothing_weights

PLAIN = dict(min_time_smoothing=0.0, min_time_swings=0.0)  # the rollout's solve alone


@pytest.fixture(scope="module")
def tasks(bench):
    return bench.random_tasks(bench.load_arm("two-link"), "two-link", 178, 1)


def min_time(task):
    x0, xg = task
    return make_ocp("min-time", Arm.from_urdf(), integrator="heun", N=100, x0=x0, x_goal=xg)


def ipopt_tf(bench, task) -> float:
    pytest.importorskip("casadi")
    x0, xg = task
    peer = bench._peer("two-link", None, "min-time", "heun", 100, None)(x0, xg)
    assert peer.success, peer.status
    return float(peer.t_final)


def rel(a, b) -> float:
    return (a - b) / abs(b)


def solve(ocp, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return SQPSolver(ocp, SQPOptions(**options)).solve()


def test_which_problems_are_minimum_time() -> None:
    arm = Arm.from_urdf()
    assert is_min_time(make_ocp("min-time", arm))
    for name in ("energy-time", "terminal-constraint", "terminal-penalty"):
        assert not is_min_time(make_ocp(name, arm)), name
    ocp = make_ocp("min-time", arm)
    R = smoothing_weights(ocp, 0.1)
    # full torque on one input over the horizon costs 0.1 w_T
    u_half = 0.5 * (ocp.u_upper - ocp.u_lower)
    np.testing.assert_allclose(ocp.N * np.diag(R) * u_half**2, 0.1 * ocp.w_T, rtol=1e-14)


def test_the_polish_reaches_ipopt_where_the_rollout_stops_a_switch_away(bench, tasks) -> None:
    """Task 84: from the rollout the SQP ends 4.5e-6 above IPOPT's t_f (an input switching a
    node later); the smoothing polish ends at IPOPT's t_f, and says so in ``starts``."""
    ocp = min_time(tasks[84])
    ref = ipopt_tf(bench, tasks[84])
    plain, res = solve(ocp, **PLAIN), solve(ocp)
    assert plain.converged and res.converged
    assert rel(plain.t_final, ref) > 1e-6, (plain.t_final, ref)
    assert rel(res.t_final, ref) <= 1e-6, (res.t_final, ref)
    assert [s["guess"] for s in res.starts] == ["rollout", "smoothed", "polished"]
    assert [s["chosen"] for s in res.starts] == [False, False, True]
    assert res.starts[0]["objective"] == pytest.approx(plain.t_final, rel=1e-12)
    # one log over rollout, smoothed and polished solves
    assert len(res.log) == res.iterations + 1
    assert [e.iteration for e in res.log] == list(range(res.iterations + 1))
    assert res.iterations == sum(s["iterations"] for s in res.starts)
    assert res.log[-1].objective == pytest.approx(res.objective, rel=1e-14)


def test_the_polish_never_makes_a_solve_worse(tasks) -> None:
    """Task 65: the polished solve ends 5.7e-6 above the rollout's t_f; the rollout's solve is
    the result, bit for bit."""
    ocp = min_time(tasks[65])
    plain, res = solve(ocp, **PLAIN), solve(ocp)
    polished = next(s for s in res.starts if s["guess"] == "polished")
    assert polished["status"] == "converged"
    assert polished["objective"] > plain.t_final * (1 + 1e-6)
    assert res.t_final == plain.t_final and np.array_equal(res.z, plain.z)
    assert next(s for s in res.starts if s["chosen"])["guess"] == "rollout"
    assert res.iterations == plain.iterations and len(res.log) == plain.iterations + 1


def test_a_long_move_is_solved_from_the_swings_too(bench, tasks) -> None:
    """Task 177: t_f 2.19 s (0.45 of the pendulum period) from the rollout; the swing through
    the hanging pose reaches IPOPT's 2.13 s.  ``min_time_swings = 0`` does not try it."""
    ocp = min_time(tasks[177])
    ref = ipopt_tf(bench, tasks[177])
    without, res = solve(ocp, min_time_swings=0.0), solve(ocp)
    assert rel(without.t_final, ref) > 1e-2
    assert rel(res.t_final, ref) <= 1e-6, (res.t_final, ref)
    chosen = next(s for s in res.starts if s["chosen"])
    assert chosen["guess"].startswith(("swing@", "fold@")), res.starts
    assert len(res.log) == res.iterations + 1


def test_a_short_move_tries_no_swing(tasks) -> None:
    res = solve(min_time(tasks[84]))
    assert res.t_final < 0.4 * 4.9
    assert not any(s["guess"].startswith(("swing@", "fold@")) for s in res.starts)


def test_repeated_minimum_time_solves_agree(tasks) -> None:
    """The smoothed stage's solver is kept between solves; nothing of one solve may change
    the next (task 84: the polish wins there)."""
    solver = SQPSolver(min_time(tasks[84]))
    a, b = solver.solve(), solver.solve()
    assert np.array_equal(a.z, b.z) and a.iterations == b.iterations
    assert [s["objective"] for s in a.starts] == [s["objective"] for s in b.starts]


def test_no_input_curvature_lets_bang_bang_inputs_converge(bench, tasks) -> None:
    """Task 138: with the dynamics' input curvature in the convexified blocks the SQP crawled
    (stationarity test passed after 71 iterations at t_f 3e-6 above IPOPT's; 320 iterations
    to reach it).  Without, the rollout's solve alone reaches IPOPT's t_f."""
    ocp = min_time(tasks[138])
    ref = ipopt_tf(bench, tasks[138])
    res = solve(ocp, **PLAIN)
    assert res.converged and res.iterations <= 40, res.iterations
    assert abs(rel(res.t_final, ref)) <= 1e-6, (res.t_final, ref)


@pytest.mark.parametrize("name", ["min-time", "energy-time"])
def test_qp_hessian_of_free_time(name) -> None:
    """The QP's stage blocks: the dynamics' curvature without its input rows and columns where
    the costs give the inputs none (min-time), the whole block otherwise (energy-time),
    eigenvalue-clipped; the Newton polish's blocks keep all of it."""
    arm = Arm.from_urdf()
    ocp = make_ocp(name, arm, N=20)
    solver = SQPSolver(ocp)
    ms = solver.ms
    rng = np.random.default_rng(3)
    z = np.clip(ms.initial_guess() + 0.1 * rng.standard_normal(ms.nz), ms.lb, ms.ub)
    y_eq = rng.standard_normal(ms.neq)
    lin = ms.linearize(z)
    (Hs, _), (Es, _) = solver._hessian(z, lin, y_eq)
    C = ms.constraint_hessian_blocks(z, ms.continuity_multipliers(y_eq), lin)
    G = lin.hessian[0]
    na = ms.na
    np.testing.assert_allclose(Es, G + C, rtol=1e-14, atol=0)  # the Newton polish's: all
    assert np.abs(C[:, na:, :]).max() > 0  # (there is input curvature to leave out)
    model = (G + C).copy()
    if name == "min-time":
        assert not np.any(G[:, na:, na:])
        model[:, na:, :] = G[:, na:, :]
        model[:, :, na:] = G[:, :, na:]
    d = solver.D[: ms.N * ms.nb].reshape(ms.N, ms.nb)
    expected = clip_eigenvalues(model, d, solver.options.regularization)
    np.testing.assert_allclose(Hs, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_time_limit_bounds_the_whole_minimum_time_solve() -> None:
    """No polish or swing starts after ``time_limit``: with 1 us the rollout's solve stops at
    its first iteration and is the only one."""
    res = solve(make_ocp("min-time", Arm.from_urdf()), time_limit=1e-6)
    assert res.status == "time_limit" and res.iterations == 0
    assert [s["guess"] for s in res.starts] == ["rollout"]
