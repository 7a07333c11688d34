"""Quick version of ``benchmarks/bench_random_tasks.py``: a few random two-link tasks of (12),
(16), (20) and (22) (fixed seed), SQP against IPOPT in the same run.

Where IPOPT succeeds the SQP must converge, reach IPOPT's objective or a lower one (relative
1e-6), and never say ``infeasible``.  The full run (200 tasks per problem, UR5, timings) is the
benchmark; see the README.
"""

from __future__ import annotations

import pytest

pytest.importorskip("casadi")

SEED, TASKS = 2, 3


def rollout_only():
    """The rollout alone (``initial_guess="rollout"``): the tests of single (22) solves below
    are about the path from that start; the default ``"auto"`` screens several starts for
    (22) and may end lower (task 6: 31.5 % below IPOPT)."""
    from arm_sqp.sqp import SQPOptions

    return SQPOptions(initial_guess="rollout")


@pytest.mark.parametrize("label", ["12", "16", "20", "22"])
def test_random_tasks_match_ipopt(bench, label, capsys) -> None:
    arm = bench.load_arm("two-link")
    tasks = bench.random_tasks(arm, "two-link", TASKS, SEED)
    assert len(tasks) == TASKS
    rows = bench.run_problem("two-link", arm, label, tasks)
    ok = [r for r in rows if r.ipopt_success]
    assert ok, "IPOPT solved none of the tasks: the check would mean nothing"
    for r in ok:
        assert r.sqp_status == "converged", (r.task, r.sqp_status)
        assert r.rel_diff <= bench.MATCH_TOL, (r.task, r.sqp_value, r.ipopt_value)
    summary = bench.summarise(rows)
    assert summary["sqp_not_converged_where_ipopt"] == 0
    assert summary["infeasible_where_ipopt"] == 0
    assert summary["match_or_better_fraction"] == 1.0
    bench.print_table("two-link", {label: rows})
    out = capsys.readouterr().out
    assert f"({label})" in out and "ratio" in out


@pytest.mark.parametrize("task", [6, 7, 14])
def test_energy_time_tasks_that_stalled(bench, task) -> None:
    """(22) tasks of seed 1 that the SQP did not finish: task 7 cycled (an ascent Newton step
    taken whole, objective 7.16e6 <-> 8.6e6 until ``max_iter``), task 14 crawled (Newton steps
    cut to alpha ~ 1e-3 for 170 iterations), task 6 (solution at t_f = t_max = 10 s) ended
    ``line_search_failed`` on unpolished QP steps while ``t_max`` bounded every copy of t_f.
    All three must now converge to IPOPT's minimum."""
    arm = bench.load_arm("two-link")
    tasks = bench.random_tasks(arm, "two-link", task + 1, 1)
    (row,) = bench.run_problem("two-link", arm, "22", tasks[task:], rollout_only())
    assert row.ipopt_success
    assert row.sqp_status == "converged", (row.sqp_status, row.sqp_iterations)
    assert abs(row.rel_diff) <= bench.MATCH_TOL, (row.sqp_value, row.ipopt_value)


def test_tasks_are_reproducible_and_holdable(bench) -> None:
    arm = bench.load_arm("two-link")
    a = bench.random_tasks(arm, "two-link", 5, SEED)
    b = bench.random_tasks(arm, "two-link", 5, SEED)
    for (x0, xg), (y0, yg) in zip(a, b, strict=True):
        assert (x0 == y0).all() and (xg == yg).all()
        assert (abs(x0[:2]) <= 3).all() and (abs(xg[:2]) <= 3).all()
        assert (x0[2:] == 0).all() and (xg[2:] == 0).all()
        assert (abs(arm.gravity(xg[:2])) <= 1000).all()  # the goal can be held


def test_newton_polish_reaches_ipopt_on_a_min_time_task(bench) -> None:
    """(20) task 86 of seed 1: with the Newton polish's old budget of 8 active-set
    corrections its Newton step never settled for 25 iterations, the convexified steps
    converged linearly and the solve stopped at the stationarity tolerance after 40
    iterations with t_f 1.4e-6 (relative) above IPOPT's.  With 40 corrections the Newton
    step is taken from iteration 5 and reaches IPOPT's t_f."""
    arm = bench.load_arm("two-link")
    tasks = bench.random_tasks(arm, "two-link", 87, 1)
    (row,) = bench.run_problem("two-link", arm, "20", tasks[86:], indices=[86])
    assert row.task == 86 and row.ipopt_success
    assert row.sqp_status == "converged"
    assert abs(row.rel_diff) <= 2e-7, (row.sqp_value, row.ipopt_value)
    assert row.sqp_iterations <= 15, row.sqp_iterations


def test_newton_correction_keeps_energy_time_superlinear(bench) -> None:
    """(22) task 2 of seed 1: its full Newton steps are rejected by their second-order
    constraint violation (times a merit penalty ~1e7).  Corrected with the convexified QP,
    the correction was the convexified step itself and the solve crawled (67 iterations);
    corrected with the Newton system it converges in a fraction of them, at IPOPT's
    objective."""
    arm = bench.load_arm("two-link")
    tasks = bench.random_tasks(arm, "two-link", 3, 1)
    (row,) = bench.run_problem("two-link", arm, "22", tasks[2:], rollout_only(), indices=[2])
    assert row.ipopt_success and row.sqp_status == "converged"
    assert abs(row.rel_diff) <= bench.MATCH_TOL, (row.sqp_value, row.ipopt_value)
    assert row.sqp_iterations <= 45, row.sqp_iterations


@pytest.mark.parametrize("task", [130, 165])
def test_energy_time_penalty_comes_down(bench, task) -> None:
    """(22) tasks of seed 1 whose merit penalty, monotone, stayed at what one degenerate QP's
    multipliers had asked for (task 165: 6.8e20 against a need of 3e7): every step was cut
    to alpha ~ 1e-5, and they ended ``max_iter`` (130) and ``line_search_failed`` (165)
    above IPOPT's objective.  With Powell's rule for the penalty both reach IPOPT's."""
    arm = bench.load_arm("two-link")
    tasks = bench.random_tasks(arm, "two-link", task + 1, 1)
    (row,) = bench.run_problem("two-link", arm, "22", tasks[task:], rollout_only(), indices=[task])
    assert row.ipopt_success
    assert row.sqp_status == "converged", (row.sqp_status, row.sqp_iterations)
    assert abs(row.rel_diff) <= bench.MATCH_TOL, (row.sqp_value, row.ipopt_value)


def test_newton_polish_stops_when_its_active_set_cycles(bench, monkeypatch) -> None:
    """(20) task 32 of seed 1, iteration 10: on the convexified QP's active set the indefinite
    Newton polish fixes a bound whose multiplier is then wrong-signed and frees it, where it
    is violated again.  The corrections are deterministic, so the polish must stop at the
    first active set it meets again (not after its whole budget) and say so; the solve then
    takes the convexified step as before."""
    from arm_sqp.ocp import make_ocp
    from arm_sqp.sqp import SQPSolver
    from arm_sqp.sqp.steps import SQPSteps

    arm = bench.load_arm("two-link")
    x0, xg = bench.random_tasks(arm, "two-link", 33, 1)[32]
    ocp = make_ocp("min-time", arm, integrator="heun", N=100, x0=x0, x_goal=xg)
    seen = {}
    newton = SQPSteps._newton_on_active_set

    def capture(self, z, lin, H, qp):
        seen["n"] = seen.get("n", 0) + 1
        if seen["n"] == 10:
            Px, q, _, _ = self._qp_values(z, lin, *H)
            seen.update(backend=self.backend, data=(Px, q, qp.x, qp.y_box))
        return newton(self, z, lin, H, qp)

    monkeypatch.setattr(SQPSteps, "_newton_on_active_set", capture)
    SQPSolver(ocp).solve()
    assert "backend" in seen
    backend, (Px, q, x, y_box) = seen["backend"], seen["data"]
    assert backend.polish_with(Px, q, x, y_box, 500) is None
    message = backend._stage.last_failure
    assert message.startswith("the active set cycled after"), message
    assert int(message.split()[-2]) < 100
    # deterministic: the same call stops at the same correction
    assert backend.polish_with(Px, q, x, y_box, 500) is None
    assert backend._stage.last_failure == message


def test_a_stalled_line_search_gets_the_watchdog(bench) -> None:
    """(22) task 9 of seed 2: its line search cut every step to 1/16 - 1/64 for about 350
    iterations and the solve ended ``max_iter``; with the watchdog's full steps it converges
    (below IPOPT's objective: another, lower minimum)."""
    arm = bench.load_arm("two-link")
    tasks = bench.random_tasks(arm, "two-link", 10, 2)
    (row,) = bench.run_problem("two-link", arm, "22", tasks[9:], indices=[9])
    assert row.ipopt_success and row.sqp_status == "converged", row.sqp_status
    assert row.sqp_iterations <= 120, row.sqp_iterations
    assert row.rel_diff <= bench.MATCH_TOL, (row.sqp_value, row.ipopt_value)
