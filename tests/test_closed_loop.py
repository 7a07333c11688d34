"""Closed-loop NMPC by real-time iteration: the report's scenarios, RTI against a converged
NMPC, determinism, warm-start strategies and faults (NaN measurement, failed QP).  The
sampling time as a multiple of the interval, the stopping rules and the loop's statuses are in
``test_sample_time.py``.

Most runs use the closed-form arm (``LagrangianArm.exact()``, about a second per run); one
runs Pinocchio on the packaged URDF and must give the same closed loop as the closed form (the
URDF reproduces the closed-form parameters exactly).
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm, InputError, LagrangianArm
from arm_sqp.mpc.closed_loop import (
    ClosedLoopConfig,
    controller_ocp,
    run_closed_loop,
    scenario_models,
)
from arm_sqp.mpc.plant import Plant
from arm_sqp.mpc.rti import RTIController, RTIOptions
from arm_sqp.qp import QPResult
from arm_sqp.sqp import SQPOptions, SQPSolver

TOL = 1e-3


@pytest.fixture(scope="module")
def arm() -> LagrangianArm:
    return LagrangianArm.exact()


@pytest.fixture(scope="module")
def nominal(arm):
    return run_closed_loop(ClosedLoopConfig(scenario="nominal"), arm)


def assert_converged(res, tol: float = TOL) -> None:
    s = res.summary()
    assert res.converged and s["status"] == "converged", s
    assert s["final_error"] < tol
    assert np.linalg.norm(res.X[-1] - res.x_goal) == pytest.approx(s["final_error"])
    # the loop stops at the first sample within tol, not later
    assert np.all(res.errors[: res.converged_at] >= tol)
    assert np.all(res.errors[res.converged_at :] < tol)
    assert len(res.errors) - 1 - res.converged_at == res.config.stay_samples
    assert s["samples_run"] < res.config.max_samples
    assert s["convergence_time_s"] == pytest.approx(res.converged_at * res.config.sample_time)
    assert s["initial_solve"]["status"] == "converged"


def test_nominal_converges_within_the_bounds(nominal):
    assert_converged(nominal)
    s = nominal.summary()
    assert s["max_input_violation"] == 0.0 and s["fallback_samples"] == 0
    # the report's 8.0 s; an independent IPOPT closed loop of the same controller: 8.2 s
    assert 7.9 <= s["convergence_time_s"] <= 8.5
    # the first two inputs are the open-loop plan's first two (exact model, exact state)
    _, U_pred = nominal.prediction
    np.testing.assert_allclose(nominal.U[:2], U_pred[:2], rtol=1e-6)
    assert nominal.Y.shape == nominal.X.shape and np.array_equal(nominal.Y, nominal.X)
    assert s["final_measured_error"] == s["final_error"]  # (deadline misses depend on load)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal", "mismatch"])
def test_an_independent_ipopt_closed_loop_converges_with_ours(arm, scenario):
    """CasADi + IPOPT, each sample solved to convergence, same controller (h = 0.05, N = 60,
    the plan's first two inputs per 0.1 s sample), plant RK4 with 10 steps per interval."""
    import casadi_peer

    config = ClosedLoopConfig(scenario=scenario)
    ours = run_closed_loop(config, arm)
    params = dict(casadi_peer.EXACT_PARAMS)
    params.update(config.mismatch if config.has_mismatch else {})
    ref = casadi_peer.simulate_closed_loop(
        150, h=0.05, N=60, substeps=1, sample_multiple=2, stop_tol=1e-3, params=params
    )
    assert set(ref.statuses) == {"Solve_Succeeded"}
    t_ref = len(ref.step_times) * 0.1
    assert abs(ours.convergence_time_s - t_ref) <= 0.1 + 1e-9, (ours.convergence_time_s, t_ref)
    # the first sample applies the same two inputs (both solve the same OCP from x0)
    np.testing.assert_allclose(ours.U[:2], ref.U[:2], rtol=1e-4, atol=1e-2)


def test_mismatch_converges(arm):
    config = ClosedLoopConfig(scenario="mismatch")
    controller = scenario_models(config, arm)
    assert (controller.b1, controller.b2) == (180.0, 45.0)
    res = run_closed_loop(config, arm)
    assert_converged(res)
    assert 7.9 <= res.convergence_time_s <= 8.5  # the report's 8.1 s
    assert res.max_input_violation == 0.0


@pytest.mark.parametrize("scenario", ["noise", "mismatch+noise"])
def test_noise_keeps_error_near_the_noise_level_and_inputs_in_bounds(arm, scenario):
    std = 1e-3
    res = run_closed_loop(ClosedLoopConfig(scenario=scenario, noise_std=std, seed=1), arm)
    s = res.summary()
    assert s["noise_std"] == std
    # the controller saw noisy states: measurement minus true state has the noise's spread
    noise = res.Y - res.X
    assert 0.7 * std < noise.std() < 1.3 * std
    assert s["max_input_violation"] == 0.0
    assert np.all(res.u_upper >= res.U) and np.all(res.u_lower <= res.U)
    # whether or not it dips below 1e-3, the true error ends within a few noise std
    assert s["final_error"] < 5 * std * np.sqrt(4)
    tail = res.errors[-20:]
    assert tail.max() < 5 * std * np.sqrt(4)


def test_noise_is_a_parameter_and_larger_noise_leaves_a_larger_error(arm):
    config = ClosedLoopConfig(scenario="noise", noise_std=3e-2, max_samples=120, seed=0)
    res = run_closed_loop(config, arm)
    assert not res.converged  # 3e-2 of noise: the 1e-3 ball is out of reach
    assert res.max_input_violation == 0.0
    assert 1e-3 < np.median(res.errors[-30:]) < 0.3


@pytest.mark.parametrize("sample_time", [0.1, 0.05])
def test_rti_with_many_sqp_iterations_is_the_converged_nmpc(arm, sample_time):
    """With 20 SQP iterations per sample the RTI controller applies the plan of the fully
    converged NMPC from the measured state: at the report's m = 2 both inputs of a sample.

    The reference is a separate SQP solve of the same OCP from the measurement, started from
    the *initial* open-loop plan shifted to the sample (not the controller's own iterate).
    From the straight-line guess the SQP would often reach other, much worse local minima at
    later samples, which the warm-started controller never visits.
    """
    config = ClosedLoopConfig(
        scenario="noise", max_samples=45, sample_time=sample_time,
        rti=RTIOptions(sqp_iterations=20),
    )  # fmt: skip
    m = config.m
    res = run_closed_loop(config, arm)
    assert res.samples_run == 45 and res.U.shape == (45 * m, 2)
    X_pred, U_pred = res.prediction
    N = U_pred.shape[0]
    for k in (0, 8, 20, 40):
        ocp = controller_ocp(config, arm, x0=res.Y[k])
        solver = SQPSolver(ocp, SQPOptions(hessian="exact", max_iter=300))
        j = k * m
        X = np.vstack([X_pred[j:], np.repeat(X_pred[-1:], j, axis=0)])[: N + 1]
        U = np.vstack([U_pred[j:], np.repeat(U_pred[-1:], j, axis=0)])[:N]
        X[0] = res.Y[k]
        ref = solver.solve(solver.ms.pack(X, U))
        assert ref.converged, (k, ref.status, ref.message)
        applied = res.U[j : j + m]
        scale = max(1.0, float(np.max(np.abs(ref.U[:m]))))
        assert np.max(np.abs(applied - ref.U[:m])) <= 1e-6 * scale, (k, applied, ref.U[:m])


def test_same_seed_same_run_other_seed_other_run(arm):
    def run(seed):
        return run_closed_loop(ClosedLoopConfig(scenario="noise", max_samples=15, seed=seed), arm)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.Y, b.Y) and np.array_equal(a.U, b.U)
    assert not np.array_equal(a.X, c.X)
    assert np.max(np.abs(a.X - c.X)) > 1e-6


def test_no_shift_warm_start_also_converges(arm, nominal):
    res = run_closed_loop(ClosedLoopConfig(rti=RTIOptions(shift="none")), arm)
    assert_converged(res)
    assert res.max_input_violation == 0.0
    assert abs(res.samples_run - nominal.samples_run) <= 10


def test_nan_measurement_falls_back_and_the_loop_recovers(arm, nominal, monkeypatch):
    measure = Plant.measure
    calls = {"n": 0}
    bad_sample = 10  # measure() is called once for the initial solve, then once per sample

    def faulty(self):
        calls["n"] += 1
        y = measure(self)
        return np.full_like(y, np.nan) if calls["n"] == bad_sample + 2 else y

    monkeypatch.setattr(Plant, "measure", faulty)
    res = run_closed_loop(ClosedLoopConfig(), arm)
    assert np.isnan(res.Y[bad_sample]).all()
    assert res.summary()["fallback_samples"] == 1
    assert res.fallback[bad_sample] == "nan_measurement"
    assert [f for i, f in enumerate(res.fallback) if i != bad_sample] == [""] * (
        res.samples_run - 1
    )
    # up to the fault the run is the nominal one; the fallback input (the previous plan's next
    # input) is finite, inside the bounds and close to what the feedback would have applied
    np.testing.assert_array_equal(res.X[: bad_sample + 1], nominal.X[: bad_sample + 1])
    assert np.all(np.isfinite(res.U)) and res.max_input_violation == 0.0
    bad = slice(2 * bad_sample, 2 * bad_sample + 2)  # the sample's two inputs
    assert np.max(np.abs(res.U[bad] - nominal.U[bad])) < 0.01 * res.u_upper.max()
    assert not np.array_equal(res.U[bad], nominal.U[bad])
    assert_converged(res)


def test_failed_qp_falls_back_and_the_loop_recovers(arm, monkeypatch):
    initialize = RTIController.initialize
    bad_solve = 10  # the 10th backend solve after the initial one, i.e. sample 9's feedback
    counter = {"n": 0}

    def initialize_then_break_one_qp(self, x0):
        out = initialize(self, x0)
        backend = self.solver.backend
        solve = backend.solve

        def flaky(*args, **kwargs):
            counter["n"] += 1
            if counter["n"] == bad_solve:
                return QPResult("failed", None, None, None)
            return solve(*args, **kwargs)

        monkeypatch.setattr(backend, "solve", flaky)
        return out

    monkeypatch.setattr(RTIController, "initialize", initialize_then_break_one_qp)
    res = run_closed_loop(ClosedLoopConfig(), arm)
    assert counter["n"] > bad_solve
    assert res.summary()["fallback_samples"] == 1
    assert res.fallback.index("qp_failed") == bad_solve - 1
    assert res.max_input_violation == 0.0
    assert_converged(res)


@pytest.mark.slow
def test_pinocchio_closed_loop_matches_the_closed_form(nominal):
    """The packaged URDF reproduces the closed-form parameters, so Pinocchio as plant and
    controller gives the same closed loop."""
    res = run_closed_loop(ClosedLoopConfig(scenario="nominal"), Arm.from_urdf())
    assert_converged(res)
    assert res.samples_run == nominal.samples_run
    np.testing.assert_allclose(res.X, nominal.X, atol=1e-6)
    np.testing.assert_allclose(res.U, nominal.U, rtol=1e-6, atol=1e-5)


def test_closed_loop_figures(arm, nominal, tmp_path):
    from arm_sqp.viz import plots
    from arm_sqp.viz import plots_closed_loop as cl

    fig = cl.plot_closed_loop(nominal, arm)
    ax_q, ax_ee, ax_z, ax_e = fig.axes
    for ax in (ax_q, ax_ee):
        labels = [line.get_label() for line in ax.get_lines()]
        assert "closed loop (nominal)" in labels and cl.PREDICTION_LABEL in labels
    (closed,) = [ln for ln in ax_q.get_lines() if ln.get_label() == "closed loop (nominal)"]
    (pred,) = [ln for ln in ax_q.get_lines() if ln.get_label() == cl.PREDICTION_LABEL]
    # drawn at the controller interval: every plant state of the run, two per sample
    np.testing.assert_array_equal(closed.get_xydata(), nominal.X_path[:, :2])
    np.testing.assert_array_equal(nominal.X_path[::2], nominal.X)
    assert pred.get_linestyle() == "--" and len(pred.get_xdata()) == 61
    title = fig._suptitle.get_text()
    assert "converged at 8." in title and "true" in title and "measured" in title
    assert ax_e.get_yscale() == "log"
    (true_line,) = [ln for ln in ax_e.get_lines() if ln.get_label() == "nominal: true"]
    np.testing.assert_allclose(true_line.get_ydata(), nominal.errors)
    # the zoom frames the approach: the goal neighbourhood, far smaller than the whole path
    lo, hi = ax_z.get_xlim()
    assert 0 < hi < 0.1 and lo == -hi

    noise = run_closed_loop(ClosedLoopConfig(scenario="noise", max_samples=100), arm)
    fig = cl.plot_closed_loop(noise, arm)
    ax_z, ax_e = fig.axes[2:]
    (dots,) = [ln for ln in ax_z.get_lines() if ln.get_label() == "measured state"]
    assert dots.get_linestyle() == "None" and len(dots.get_xdata()) > 10
    (meas,) = [ln for ln in ax_e.get_lines() if ln.get_label() == "noise: measured"]
    np.testing.assert_allclose(meas.get_ydata(), noise.measured_errors)
    assert "not converged" in fig._suptitle.get_text()

    fig = cl.plot_scenarios({"nominal": nominal, "noise": noise}, arm)
    labels = {line.get_label() for ax in fig.axes for line in ax.get_lines()}
    assert {"nominal", "noise", "open-loop prediction (nominal)"} <= labels
    fig = cl.plot_approach({"nominal": nominal, "noise": noise}, arm)
    t0 = cl.approach_time({"nominal": nominal, "noise": noise})
    assert 3.0 < t0 < 7.0
    assert all(ln.get_xdata().min() >= t0 - 1e-9 for ln in fig.axes[0].get_lines()[:1])

    fig = cl.plot_convergence({"nominal": nominal, "noise": noise})
    ax_e, ax_t = fig.axes
    assert ax_e.get_yscale() == "log" and ax_t.get_yscale() == "log"
    np.testing.assert_allclose(ax_e.get_lines()[0].get_ydata(), nominal.errors)
    assert plots.save(fig, tmp_path / "c.png").stat().st_size > 20_000

    empty = run_closed_loop(ClosedLoopConfig(x0=tuple(nominal.x_goal), converge="first"), arm)
    with pytest.raises(InputError, match="no samples"):
        cl.plot_closed_loop(empty, arm)
