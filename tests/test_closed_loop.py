"""Closed-loop NMPC by real-time iteration: the report's scenarios, RTI against a converged
NMPC, determinism, warm-start strategies and faults (NaN measurement, failed QP).

Most runs use the closed-form arm (``LagrangianArm.exact()``, about a second per run); one
runs Pinocchio on the packaged URDF and must give the same closed loop as the closed form (the
URDF reproduces the closed-form parameters exactly).
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm, InputError, LagrangianArm
from arm_sqp.closed_loop import (
    ClosedLoopConfig,
    controller_ocp,
    run_closed_loop,
    scenario_models,
)
from arm_sqp.plant import Plant
from arm_sqp.qp import QPResult
from arm_sqp.rti import RTIController, RTIOptions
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
    assert np.all(res.errors[:-1] >= tol)
    assert s["steps"] < res.config.samples
    assert s["convergence_time_s"] == pytest.approx(s["steps"] * res.config.dt)
    assert s["initial_solve"] == "converged"


def test_nominal_converges_within_the_bounds(nominal):
    assert_converged(nominal)
    s = nominal.summary()
    assert s["max_input_violation"] == 0.0 and s["fallback_samples"] == 0
    # about 10 s: the receding terminal penalty pulls the state in exponentially (SPEC 4)
    assert 5.0 < s["convergence_time_s"] < 15.0
    # the first input is the open-loop plan's first input (exact model, exact state)
    _, U_pred = nominal.prediction
    np.testing.assert_allclose(nominal.U[0], U_pred[0], rtol=1e-6)
    assert nominal.Y.shape == (nominal.steps, 4) and np.array_equal(nominal.Y, nominal.X[:-1])


def test_mismatch_converges(arm):
    config = ClosedLoopConfig(scenario="mismatch")
    controller = scenario_models(config, arm)
    assert (controller.b1, controller.b2) == (180.0, 45.0)
    res = run_closed_loop(config, arm)
    assert_converged(res)
    assert res.max_input_violation == 0.0


@pytest.mark.parametrize("scenario", ["noise", "mismatch+noise"])
def test_noise_keeps_error_near_the_noise_level_and_inputs_in_bounds(arm, scenario):
    std = 1e-3
    res = run_closed_loop(ClosedLoopConfig(scenario=scenario, noise_std=std, seed=1), arm)
    s = res.summary()
    assert s["noise_std"] == std
    # the controller saw noisy states: measurement minus true state has the noise's spread
    noise = res.Y - res.X[:-1]
    assert 0.7 * std < noise.std() < 1.3 * std
    assert s["max_input_violation"] == 0.0
    assert np.all(res.u_upper >= res.U) and np.all(res.u_lower <= res.U)
    # whether or not it dips below 1e-3, the true error ends within a few noise std
    assert s["final_error"] < 5 * std * np.sqrt(4)
    tail = res.errors[-20:]
    assert tail.max() < 5 * std * np.sqrt(4)


def test_noise_is_a_parameter_and_larger_noise_leaves_a_larger_error(arm):
    config = ClosedLoopConfig(scenario="noise", noise_std=3e-2, samples=120, seed=0)
    res = run_closed_loop(config, arm)
    assert not res.converged  # 3e-2 of noise: the 1e-3 ball is out of reach
    assert res.max_input_violation == 0.0
    assert 1e-3 < np.median(res.errors[-30:]) < 0.3


def test_rti_with_many_sqp_iterations_is_the_converged_nmpc(arm):
    """With 20 SQP iterations per sample the RTI controller applies the first input of the
    fully converged NMPC from the measured state.

    The reference is a separate SQP solve of the same OCP from the measurement, started from
    the *initial* open-loop plan shifted to the sample (not the controller's own iterate).
    From the straight-line guess the SQP would often reach other, much worse local minima at
    later samples, which the warm-started controller never visits.
    """
    config = ClosedLoopConfig(scenario="noise", samples=45, rti=RTIOptions(sqp_iterations=20))
    res = run_closed_loop(config, arm)
    X_pred, U_pred = res.prediction
    N = U_pred.shape[0]
    for k in (0, 8, 20, 40):
        ocp = controller_ocp(config, arm, x0=res.Y[k])
        solver = SQPSolver(ocp, SQPOptions(hessian="exact", max_iter=300))
        X = np.vstack([X_pred[k:], np.repeat(X_pred[-1:], k, axis=0)])[: N + 1]
        U = np.vstack([U_pred[k:], np.repeat(U_pred[-1:], k, axis=0)])[:N]
        X[0] = res.Y[k]
        ref = solver.solve(solver.ms.pack(X, U))
        assert ref.converged, (k, ref.status, ref.message)
        scale = max(1.0, float(np.max(np.abs(ref.U[0]))))
        assert np.max(np.abs(res.U[k] - ref.U[0])) <= 1e-6 * scale, (k, res.U[k], ref.U[0])


def test_same_seed_same_run_other_seed_other_run(arm):
    def run(seed):
        return run_closed_loop(ClosedLoopConfig(scenario="noise", samples=15, seed=seed), arm)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.Y, b.Y) and np.array_equal(a.U, b.U)
    assert not np.array_equal(a.X, c.X)
    assert np.max(np.abs(a.X - c.X)) > 1e-6


def test_no_shift_warm_start_also_converges(arm, nominal):
    res = run_closed_loop(ClosedLoopConfig(rti=RTIOptions(shift="none")), arm)
    assert_converged(res)
    assert res.max_input_violation == 0.0
    assert abs(res.steps - nominal.steps) <= 10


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
    assert [f for i, f in enumerate(res.fallback) if i != bad_sample] == [""] * (res.steps - 1)
    # up to the fault the run is the nominal one; the fallback input (the previous plan's next
    # input) is finite, inside the bounds and close to what the feedback would have applied
    np.testing.assert_array_equal(res.X[: bad_sample + 1], nominal.X[: bad_sample + 1])
    assert np.all(np.isfinite(res.U)) and res.max_input_violation == 0.0
    assert np.max(np.abs(res.U[bad_sample] - nominal.U[bad_sample])) < 0.01 * res.u_upper.max()
    assert not np.array_equal(res.U[bad_sample], nominal.U[bad_sample])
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
    assert res.steps == nominal.steps
    np.testing.assert_allclose(res.X, nominal.X, atol=1e-6)
    np.testing.assert_allclose(res.U, nominal.U, rtol=1e-6, atol=1e-5)


def test_closed_loop_figures(arm, nominal, tmp_path):
    from arm_sqp import plots

    fig = plots.plot_closed_loop(nominal, arm)
    ax_q, ax_ee = fig.axes
    for ax in (ax_q, ax_ee):
        labels = [line.get_label() for line in ax.get_lines()]
        assert "closed loop (nominal)" in labels and plots.PREDICTION_LABEL in labels
    (closed,) = [ln for ln in ax_q.get_lines() if ln.get_label() == "closed loop (nominal)"]
    (pred,) = [ln for ln in ax_q.get_lines() if ln.get_label() == plots.PREDICTION_LABEL]
    np.testing.assert_array_equal(closed.get_xydata(), nominal.X[:, :2])
    assert pred.get_linestyle() == "--" and len(pred.get_xdata()) == 61
    assert "converged in 10" in fig._suptitle.get_text()

    noise = run_closed_loop(ClosedLoopConfig(scenario="noise", samples=20), arm)
    fig = plots.plot_scenarios({"nominal": nominal, "noise": noise}, arm)
    torque_axes = [ax for ax in fig.axes if ax.get_subplotspec().colspan.start == 2]
    for ax, i in zip(torque_axes, range(2), strict=True):
        # torques of about a hundred Nm against bounds of 1000 Nm: the axis fits the torques
        lo, hi = ax.get_ylim()
        assert hi < 1000 and lo > -1000 and hi >= nominal.U[:, i].max()
        assert any("1000 Nm (off scale)" in t.get_text() for t in ax.texts)
    labels = {line.get_label() for ax in fig.axes for line in ax.get_lines()}
    assert {"nominal", "noise", "open-loop prediction (nominal)"} <= labels

    fig = plots.plot_convergence({"nominal": nominal, "noise": noise})
    ax_e, ax_t = fig.axes
    assert ax_e.get_yscale() == "log" and ax_t.get_yscale() == "log"
    np.testing.assert_allclose(ax_e.get_lines()[0].get_ydata(), nominal.errors)
    assert plots.save(fig, tmp_path / "c.png").stat().st_size > 20_000

    empty = run_closed_loop(ClosedLoopConfig(x0=tuple(nominal.x_goal)), arm)
    with pytest.raises(InputError, match="no samples"):
        plots.plot_closed_loop(empty, arm)
