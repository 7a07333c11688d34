"""The sampling time as a multiple m of the controller interval, the stopping rules, and how a
closed loop ends (converged, max samples, failed initial solve, failing controller).

All runs use the closed-form arm (``LagrangianArm.exact()``, under a second each).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from arm_sqp import InputError, LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, controller_ocp, run_closed_loop
from arm_sqp.mpc.plant import Plant
from arm_sqp.mpc.rti import RTIController, RTIOptions, sample_multiple
from arm_sqp.qp import QPResult
from cli_helpers import run_main


@pytest.fixture(scope="module")
def arm() -> LagrangianArm:
    return LagrangianArm.exact()


def old_loop(arm, h: float, substeps: int, plant_substeps: int, samples: int, tol: float):
    """The closed loop as it was before the sampling time became a multiple of h: one input
    per sample, held for the whole sample, shift by one interval, stop at the first sample
    with ``||x - x_goal|| < tol``."""
    config = ClosedLoopConfig(h=h, sample_time=h, substeps=substeps)
    ocp = controller_ocp(config, arm)
    plant = Plant(arm, ocp.x0, dt=h, substeps=plant_substeps)
    ctrl = RTIController(ocp, RTIOptions())
    X, U = [plant.x.copy()], []
    ctrl.initialize(plant.measure())
    for _ in range(samples):
        if np.linalg.norm(plant.x - ocp.x_goal) < tol:
            break
        res = ctrl.feedback(plant.measure())
        U.append(res.u)
        X.append(plant.step(res.u))
        ctrl.shift()
        ctrl.prepare()
    return np.array(X), np.array(U)


def test_m_equal_1_is_exactly_the_old_loop(arm):
    config = ClosedLoopConfig(
        h=0.1, sample_time=0.1, substeps=2, plant_substeps=10, converge="first", max_samples=150
    )
    assert config.m == 1
    res = run_closed_loop(config, arm)
    X, U = old_loop(arm, 0.1, 2, 10, 150, 1e-3)
    assert res.converged and res.samples_run == len(U)
    np.testing.assert_array_equal(res.X, X)
    np.testing.assert_array_equal(res.U, U)
    np.testing.assert_array_equal(res.X_path, res.X)


def test_shift_moves_the_plan_by_m_intervals(arm):
    for m in (1, 2, 5):
        ocp = controller_ocp(ClosedLoopConfig(), arm)
        ctrl = RTIController(ocp, RTIOptions(), sample_time=m * ocp.h)
        assert ctrl.m == m
        ctrl.initialize(ocp.x0)
        X0, U0 = ctrl.plan
        ms, N = ctrl.ms, ocp.N
        y_box0 = ctrl.y_box.copy()
        cont0 = ctrl.y_eq[ms.nx : ms.nx + ms.n_cont].reshape(N, ms.na).copy()
        ctrl.shift()
        X1, U1 = ctrl.plan
        np.testing.assert_array_equal(X1[: N - m], X0[m:N])
        np.testing.assert_array_equal(U1[: N - m], U0[m:])
        np.testing.assert_array_equal(X1[N - m : N], np.repeat(X0[-1:], m, axis=0))
        np.testing.assert_array_equal(X1[N], X0[N])
        np.testing.assert_array_equal(U1[N - m :], np.repeat(U0[-1:], m, axis=0))
        yb0 = y_box0[: N * ms.nb].reshape(N, ms.nb)
        yb1 = ctrl.y_box[: N * ms.nb].reshape(N, ms.nb)
        np.testing.assert_array_equal(yb1[: N - m], yb0[m:])
        cont1 = ctrl.y_eq[ms.nx : ms.nx + ms.n_cont].reshape(N, ms.na)
        np.testing.assert_array_equal(cont1[: N - m], cont0[m:])
        np.testing.assert_array_equal(cont1[N - m :], np.repeat(cont0[-1:], m, axis=0))
        # the feedback hands out the first m inputs of the plan
        fb = ctrl.feedback(ocp.x0)
        assert fb.u_plan.shape == (m, 2) and np.array_equal(fb.u, fb.u_plan[0])


def test_shift_moves_slacks_and_path_multipliers(arm):
    """With path rows the slacks (nodes 1..N) and their rows' multipliers move by ``m`` nodes
    too, the last ``m`` taking the old last node's; the other rows' multipliers (``x_0 = x``)
    stay.  On random vectors, against the moves written out block by block."""
    from arm_sqp.ocp.terms import HalfSpace, KeepOutSphere

    rng = np.random.default_rng(0)
    for m in (1, 3):
        ocp = controller_ocp(ClosedLoopConfig(), arm).with_options(
            N=12, constraints=(KeepOutSphere((1.5, 0.0, -0.4), 0.2), HalfSpace((0, 0, 1), -1.9))
        )
        ctrl = RTIController(ocp, RTIOptions(), sample_time=m * ocp.h)
        ms, N = ctrl.ms, ocp.N
        assert ms.ng == 2
        ctrl.z, ctrl.y_box = rng.standard_normal(ms.nz), rng.standard_normal(ms.nz)
        ctrl.y_eq = rng.standard_normal(ms.neq)
        z0, yb0, ye0 = ctrl.z.copy(), ctrl.y_box.copy(), ctrl.y_eq.copy()
        ctrl.shift()
        for new, old in ((ctrl.z, z0), (ctrl.y_box, yb0)):
            s0, s1 = old[ms.i_s], new[ms.i_s]
            np.testing.assert_array_equal(s1[: N - m], s0[m:])
            np.testing.assert_array_equal(s1[N - m :], np.repeat(s0[-1:], m, axis=0))
        rows = slice(ms.path_row0, ms.term_row0)
        p0, p1 = ye0[rows].reshape(N, 2), ctrl.y_eq[rows].reshape(N, 2)
        np.testing.assert_array_equal(p1[: N - m], p0[m:])
        np.testing.assert_array_equal(p1[N - m :], np.repeat(p0[-1:], m, axis=0))
        np.testing.assert_array_equal(ctrl.y_eq[: ms.nx], ye0[: ms.nx])
        yb_final = slice(N * ms.nb, N * ms.nb + ms.na)
        np.testing.assert_array_equal(ctrl.y_box[yb_final], yb0[yb_final])


@pytest.mark.parametrize(
    "h, sample_time",
    [(0.05, 0.0), (0.05, -0.1), (0.05, 0.075), (0.05, 0.12), (0.1, 0.05), (0.0, 0.1),
     (0.05, float("nan"))],
)  # fmt: skip
def test_a_bad_sample_multiple_is_refused_naming_both_values(arm, h, sample_time):
    with pytest.raises(InputError) as info:
        ClosedLoopConfig(h=h, sample_time=sample_time)
    text = str(info.value)
    assert f"{h:g}" in text and f"{sample_time:g}" in text
    if h > 0:
        ocp = controller_ocp(ClosedLoopConfig(), arm, h=h)
        with pytest.raises(InputError, match="sampl"):
            RTIController(ocp, sample_time=sample_time)


def test_sample_multiple_tolerates_rounding_and_refuses_more_than_the_horizon(arm):
    assert sample_multiple(0.1, 0.3) == 3  # 0.3 / 0.1 = 2.9999999999999996
    assert sample_multiple(0.05, 0.1) == 2 and sample_multiple(0.05, 0.05) == 1
    with pytest.raises(InputError, match="horizon"):
        ClosedLoopConfig(N=3, h=0.05, sample_time=0.2)
    with pytest.raises(InputError, match="horizon"):
        RTIController(controller_ocp(ClosedLoopConfig(), arm, N=3), sample_time=0.2)


def test_cli_refuses_a_sample_time_that_is_no_multiple(capsys):
    code, out, err = run_main(
        capsys, "closed-loop", "--model", "closed-form", "--dt", "0.05", "--sample-time", "0.12"
    )
    assert code == 2 and "0.12" in err and "0.05" in err and len(err.strip().splitlines()) == 1
    code, out, err = run_main(capsys, "closed-loop", "--model", "closed-form", "--dt", "0.03")
    assert code == 2 and "0.1" in err and "0.03" in err


def test_plan_applies_m_inputs_and_hold_one(arm):
    plan = run_closed_loop(ClosedLoopConfig(max_samples=20), arm)
    hold = run_closed_loop(ClosedLoopConfig(max_samples=20, apply="hold"), arm)
    for res in (plan, hold):
        assert res.U.shape == (40, 2) and res.X_path.shape == (41, 4)
        np.testing.assert_array_equal(res.X_path[::2], res.X)
    # hold: the sample's two intervals get the same input; plan: the plan's first two differ
    np.testing.assert_array_equal(hold.U[0::2], hold.U[1::2])
    assert np.max(np.abs(plan.U[0::2] - plan.U[1::2])) > 1.0
    _, U_pred = plan.prediction
    np.testing.assert_allclose(plan.U[:2], U_pred[:2], rtol=1e-9)
    np.testing.assert_allclose(hold.U[:2], U_pred[[0, 0]], rtol=1e-9)
    # the plant integrated each input over h: replay it independently
    replay = Plant(arm, plan.X[0], dt=0.05, substeps=10)
    states = [replay.step(u) for u in plan.U]
    np.testing.assert_allclose(states, plan.X_path[1:], rtol=0, atol=1e-12)


def test_plant_applies_a_sequence_like_single_steps(arm):
    x0 = np.array([0.3, -0.2, 0.1, 0.4])
    U = np.array([[10.0, -5.0], [-20.0, 3.0], [0.0, 1.0]])
    a, b = Plant(arm, x0, dt=0.05, substeps=4), Plant(arm, x0, dt=0.05, substeps=4)
    final = a.step(U)
    singles = [b.step(u) for u in U]
    np.testing.assert_array_equal(final, singles[-1])
    np.testing.assert_array_equal(a.last_path, np.array(singles))
    with pytest.raises(InputError, match="shape"):
        a.step(np.zeros((2, 3)))


def test_the_noise_run_crosses_the_tolerance_but_does_not_stay(arm):
    """The report's "never converges" is the staying rule; a first crossing would stop."""
    stay = run_closed_loop(ClosedLoopConfig(scenario="noise"), arm)
    s = stay.summary()
    assert s["status"] == "max_samples" and s["samples_run"] == 150
    t_true = s["first_below_tol_s"]["true"]
    assert t_true is not None and 7.5 < t_true < 10.0
    assert np.isclose(t_true, np.flatnonzero(stay.errors < 1e-3)[0] * 0.1)
    # the longest stretch within the tolerance is shorter than the required 1 s
    inside = np.r_[stay.errors < 1e-3, False]
    runs, n = [], 0
    for flag in inside:
        n = n + 1 if flag else 0
        runs.append(n)
    assert max(runs) <= stay.config.stay_samples
    # both errors are recorded at every sample; the measured one is the noisier
    assert stay.Y.shape == stay.X.shape
    assert np.median(stay.measured_errors[-30:]) > np.median(stay.errors[-30:])
    assert s["final_measured_error"] == pytest.approx(np.linalg.norm(stay.Y[-1] - stay.x_goal))

    from arm_sqp.cli.closed_loop_text import status_text

    assert f"first at {t_true:.1f} s, but never for 1 s" in status_text(stay)
    first = run_closed_loop(ClosedLoopConfig(scenario="noise", converge="first"), arm)
    assert first.converged and first.convergence_time_s == pytest.approx(t_true)
    np.testing.assert_array_equal(first.X, stay.X[: first.samples_run + 1])  # same run up to it
    measured = run_closed_loop(
        ClosedLoopConfig(scenario="noise", converge="first", stop_on="measured"), arm
    )
    t_meas = s["first_below_tol_s"]["measured"]
    assert measured.converged and measured.convergence_time_s == pytest.approx(t_meas)
    assert measured.measured_errors[-1] < 1e-3


def test_stay_rule_reports_the_start_of_the_stretch(arm):
    first = run_closed_loop(ClosedLoopConfig(converge="first"), arm)
    stay = run_closed_loop(ClosedLoopConfig(stay_time=0.5), arm)
    assert stay.convergence_time_s == pytest.approx(first.convergence_time_s)
    assert stay.samples_run == first.samples_run + 5
    assert np.all(stay.errors[stay.converged_at :] < 1e-3)


def test_an_infeasible_initial_solve_stops_before_any_sample(arm, capsys):
    res = run_closed_loop(ClosedLoopConfig(scenario="noise", noise_std=10.0), arm)
    assert res.status == "initial_solve_failed" and res.samples_run == 0
    assert res.init_status not in ("converged", "max_iter") and res.U.shape == (0, 2)
    assert res.init_message and res.summary()["initial_solve"]["message"] == res.init_message
    code, out, err = run_main(
        capsys, "closed-loop", "--model", "closed-form", "--scenario", "noise",
        "--noise-std", "10", "--json",
    )  # fmt: skip
    assert code == 1 and "initial solve" in err and len(err.strip().splitlines()) == 1


def test_a_controller_that_keeps_failing_stops_with_its_status(arm, monkeypatch):
    initialize = RTIController.initialize

    def initialize_then_break_every_qp(self, x0):
        out = initialize(self, x0)
        monkeypatch.setattr(
            self.solver.backend, "solve", lambda *a, **k: QPResult("failed", None, None, None)
        )
        return out

    monkeypatch.setattr(RTIController, "initialize", initialize_then_break_every_qp)
    res = run_closed_loop(ClosedLoopConfig(max_fallbacks=4), arm)
    assert res.status == "controller_failed" and res.samples_run == 4
    assert res.fallback == ["qp_failed"] * 4 and res.summary()["fallback_samples"] == 4


def test_deadline_misses_count_steps_longer_than_the_sample(arm):
    res = run_closed_loop(ClosedLoopConfig(max_samples=10), arm)
    assert res.deadline_misses == 0 == res.summary()["deadline_misses"]
    slow = dataclasses.replace(res, prepare_s=res.prepare_s + np.r_[0.2, 0.0, 0.15, [0.0] * 7])
    assert slow.deadline_misses == 2 and slow.summary()["deadline_misses"] == 2
