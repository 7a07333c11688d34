"""The state estimator (issue 24): the filter's model and Jacobians against finite
differences, the EKF against a plain numpy EKF on the report's closed form (its own RK4, its
own eq. 8, complex-step Jacobians), offset removal on constant mismatch, positions-only
measurement, the detectability and covariance refusals, repeatability, the delay's pieces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm, LagrangianArm
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import make_step_kernel
from arm_sqp.errors import InputError
from arm_sqp.estimation import (
    EstimatorOptions,
    ExtendedKalmanFilter,
    covariances,
    pieces,
    propagate,
)
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, build_controller, run_closed_loop
from arm_sqp.mpc.offset_free import EstimatingController, split_at_grid
from arm_sqp.mpc.plant import Plant

THREE_LINK = Path(__file__).resolve().parents[1] / "examples" / "three_link.urdf"
EKF_INPUT = EstimatorOptions(kind="ekf", disturbance="input")


@pytest.fixture(scope="module")
def three_link():
    return Arm.from_urdf(THREE_LINK)


# -- the filter's model -------------------------------------------------------------------------
@pytest.mark.parametrize("dynamics", ["compiled", "interpreted"])
def test_propagation_jacobians_against_finite_differences(three_link, dynamics):
    """``propagate`` over pieces of unequal length (a delay cuts a sample so) with a
    disturbance: its ``dx/dx`` and ``dx/dd`` against central differences of its own end state
    (and the end state against the plain integrator step, piece by piece)."""
    model = three_link
    kernel = make_step_kernel(model, Integrator("rk4", 1), dynamics)
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.3, 0.3, 3)])
    d = rng.uniform(-2.0, 2.0, 3)
    U = model.gravity(x[:3]) + rng.uniform(-3.0, 3.0, (3, 3))
    durations = np.array([0.02, 0.05, 0.03])
    x_end, A, A_d = propagate(kernel, x, d, U, durations)
    ref = x.copy()
    for u, h in zip(U, durations, strict=True):
        ref = Integrator("rk4", 1).step(model, ref, u + d, h)
    np.testing.assert_allclose(x_end, ref, rtol=0, atol=1e-12)
    eps = 1e-6
    fd_x = np.column_stack([
        (propagate(kernel, x + eps * e, d, U, durations)[0]
         - propagate(kernel, x - eps * e, d, U, durations)[0]) / (2 * eps)
        for e in np.eye(6)
    ])  # fmt: skip
    fd_d = np.column_stack([
        (propagate(kernel, x, d + eps * e, U, durations)[0]
         - propagate(kernel, x, d - eps * e, U, durations)[0]) / (2 * eps)
        for e in np.eye(3)
    ])  # fmt: skip
    np.testing.assert_allclose(A, fd_x, rtol=0, atol=1e-7 * max(1.0, np.abs(fd_x).max()))
    np.testing.assert_allclose(A_d, fd_d, rtol=0, atol=1e-7 * max(1.0, np.abs(fd_d).max()))


def test_pieces_and_grid_split():
    """The pieces of a sent sequence over a window, and their cut at the controller grid."""
    U = np.array([[1.0], [2.0]])
    got_U, got_d = pieces(U, 0.05, 0.03, 0.04)  # [0.03, 0.07): input 0 then input 1
    np.testing.assert_allclose(got_U[:, 0], [1.0, 2.0])
    np.testing.assert_allclose(got_d, [0.02, 0.02])
    got_U, got_d = pieces(U, 0.05, 0.08, 0.05)  # past the end: the last input held on
    np.testing.assert_allclose(got_U[:, 0], [2.0])
    np.testing.assert_allclose(got_d, [0.05])
    assert pieces(U, 0.05, 0.0, 0.0)[1].size == 0
    cut_U, cut_d, marks = split_at_grid(np.array([[0.0], [1.0], [2.0]]),
                                        np.array([0.03, 0.05, 0.02]), 0.05, 2)  # fmt: skip
    np.testing.assert_allclose(cut_d, [0.03, 0.02, 0.03, 0.02])
    np.testing.assert_allclose(cut_U[:, 0], [0.0, 1.0, 1.0, 2.0])
    np.testing.assert_array_equal(marks, [1, 3])


def test_plant_durations_of_dt_are_the_plain_step(three_link):
    u = three_link.gravity(np.zeros(3)) + 1.0
    a, b = (Plant(three_link, np.zeros(6), dt=0.05, substeps=10) for _ in range(2))
    a.step(np.tile(u, (2, 1)))
    b.step(np.tile(u, (2, 1)), durations=[0.05, 0.05])
    np.testing.assert_array_equal(a.x, b.x)
    c = Plant(three_link, np.zeros(6), dt=0.05, substeps=10)
    c.step(np.tile(u, (3, 1)), durations=[0.02, 0.03, 0.05])  # the same 0.1 s in three pieces
    np.testing.assert_allclose(c.x, a.x, rtol=0, atol=1e-9)
    with pytest.raises(InputError, match="durations"):
        c.step(u, durations=[0.0])


# -- the EKF against an independent one -----------------------------------------------------------
def _eq8(x, u, p):
    """The report's eq. 8 written out (complex-safe): ``xdot = [dq, B^-1 (u - C dq - G)]``."""
    q1, q2, v1, v2 = x
    b11, b12 = p.b1 + p.b2 * np.cos(q2), p.b3 + p.b4 * np.cos(q2)
    h = -p.c1 * np.sin(q2)
    cdq = np.array([h * v2 * v1 + h * (v1 + v2) * v2, -h * v1 * v1])
    g = np.array([p.g1 * np.cos(q1) + p.g2 * np.cos(q1 + q2), p.g2 * np.cos(q1 + q2)])
    r = u - cdq - g
    det = b11 * p.b5 - b12 * b12
    return np.array([v1, v2, (p.b5 * r[0] - b12 * r[1]) / det, (b11 * r[1] - b12 * r[0]) / det])


def _rk4(x, u, h, p):
    k1 = _eq8(x, u, p)
    k2 = _eq8(x + 0.5 * h * k1, u, p)
    k3 = _eq8(x + 0.5 * h * k2, u, p)
    k4 = _eq8(x + h * k3, u, p)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _transition(xi, U, durations, p):
    x, d = xi[:4], xi[4:]
    for u, h in zip(U, durations, strict=True):
        x = _rk4(x, u + d, h, p)
    return np.concatenate([x, d])


def _complex_step(fun, xi):
    eps = 1e-30
    return np.column_stack([fun(xi + 1j * eps * e).imag / eps for e in np.eye(xi.size)])


def test_ekf_against_a_plain_numpy_ekf_on_the_closed_form():
    """Positions-only measurement with an input disturbance on the report's closed form: the
    package's filter (its kernel, its chained sensitivities, Joseph form) and a textbook EKF
    written here (eq. 8, RK4 and complex-step Jacobians of its own) give the same posteriors,
    priors and covariances to rounding over 25 noisy samples; the start over a 30 ms delay is
    the plain posterior predicted over it, to first order in the update."""
    p = LagrangianArm.exact()
    kernel = make_step_kernel(p, Integrator("rk4", 1), "interpreted")
    rng = np.random.default_rng(7)
    T, h, tau = 0.1, 0.05, 0.03
    idx = np.array([0, 1])
    W = np.diag([1e-8, 1e-8, 1e-6, 1e-6, 1.0, 1.0])
    V = np.eye(2) * 1e-6
    P0 = np.diag([1e-6] * 4 + [1e4] * 2)
    x_prior = np.array([-5.0, -4.0, 0.0, 0.0])
    ekf = ExtendedKalmanFilter(kernel, idx, W, V, P0, x_prior, 2, T)
    C = np.eye(6)[idx]
    xi, P = np.concatenate([x_prior, np.zeros(2)]), P0.copy()  # the plain filter's prior
    x_true, d_true = x_prior + [1e-3, -1e-3, 0.0, 0.0], np.array([30.0, -10.0])
    U_delay = None
    for _ in range(25):
        y = x_true + 1e-3 * rng.standard_normal(4)
        K = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)  # plain update
        xi = xi + K @ (y[idx] - C @ xi)
        P = (np.eye(6) - K @ C) @ P
        start = ekf.update(y)
        if U_delay is None:
            np.testing.assert_allclose(start, xi, rtol=1e-10, atol=1e-10)
        else:
            want = _transition(xi, U_delay, [tau], p)
            moved, off = np.abs(start - xi).max(), np.abs(start - want).max()
            assert off <= 5e-3 * moved  # (second order in the update: 1e-6 against 1e-2)
        U = p.gravity(x_true[:2]) + rng.uniform(-200, 200, (2, 2))
        x_true = _transition(np.concatenate([x_true, d_true]), U, [h, h], p)[:4]
        U_delay = U[1:]  # (the last input goes on over the next delay)
        ekf.predict(U, np.array([h, h]), U_delay, np.array([tau]))
        np.testing.assert_allclose(ekf.xi, xi, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ekf.P, P, rtol=1e-7, atol=1e-12 * np.abs(P).max())
        A = _complex_step(lambda z, U=U: _transition(z, U, [h, h], p), xi)  # plain prediction
        xi = _transition(xi, U, [h, h], p).real
        P = A @ P @ A.T + W
        np.testing.assert_allclose(ekf.xi_prior, xi, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ekf.P_prior, P, rtol=1e-7, atol=1e-12 * np.abs(P).max())
    assert np.abs(xi[4:] - d_true).max() < 0.05 * np.abs(d_true).max()  # it did estimate d


# -- the closed loop ------------------------------------------------------------------------------
def test_offset_removed_on_constant_mismatch(three_link):
    """The 3-link arm with inertias x0.9: without the estimator it stays far from its goal;
    with the EKF and an input disturbance it converges, and the estimate equals the gravity
    error at the goal, G_controller(q_g) - G_plant(q_g), from Pinocchio (what the plant needs
    beyond what the controller's model gives)."""
    plain = run_closed_loop(ClosedLoopConfig.for_model(three_link, scenario="mismatch"),
                            three_link)  # fmt: skip
    assert not plain.converged and plain.final_error > 0.05
    cfg = ClosedLoopConfig.for_model(three_link, scenario="mismatch", estimator=EKF_INPUT)
    ctrl = build_controller(cfg, three_link)
    res = run_closed_loop(cfg, three_link, controller=ctrl)
    assert res.converged and res.final_error < cfg.tol
    qg = np.asarray(cfg.x_goal)[:3]
    want = ctrl.ocp.model.gravity(qg) - three_link.gravity(qg)
    assert np.abs(want).max() > 0.1  # (a real offset)
    np.testing.assert_allclose(res.disturbance_estimates[-1], want, rtol=0,
                               atol=2e-3 * np.abs(want).max())  # fmt: skip
    np.testing.assert_allclose(res.model_errors[-1], want, rtol=0, atol=2e-3 * np.abs(want).max())
    assert np.abs(res.estimates[-1] - res.X[len(res.estimates) - 1]).max() < 1e-4


def test_positions_only_estimates_the_velocities(three_link):
    est = EstimatorOptions(kind="ekf", disturbance="input", measure="position")
    res = run_closed_loop(
        ClosedLoopConfig.for_model(three_link, scenario="mismatch", estimator=est), three_link
    )
    assert res.converged
    K = len(res.estimates)
    vel_err = np.abs(res.estimates[:, 3:] - res.X[:K, 3:]).max(axis=1)
    assert vel_err[-10:].max() < 1e-3 < vel_err.max()  # the velocities were estimated, not seen


def test_repeated_runs_identical_and_a_reused_controller_too():
    """The same noisy mismatch run four times: twice on one controller, once on it after a
    run with another seed, once on a fresh one: bit for bit the same states, inputs and
    estimates."""
    arm = Arm.from_urdf()
    cfg, other = (
        ClosedLoopConfig.for_model(arm, scenario="mismatch+noise", estimator=EKF_INPUT,
                                   max_samples=30, seed=seed)
        for seed in (4, 5)
    )  # fmt: skip
    ctrl = build_controller(cfg, arm)
    runs = [run_closed_loop(cfg, arm, controller=ctrl) for _ in range(2)]
    ctrl.reset()
    run_closed_loop(other, arm, controller=ctrl)
    ctrl.reset()
    runs.append(run_closed_loop(cfg, arm, controller=ctrl))
    runs.append(run_closed_loop(cfg, arm))
    for r in runs[1:]:
        for field in ("X", "U", "Y", "estimates", "disturbance_estimates"):
            np.testing.assert_array_equal(getattr(r, field), getattr(runs[0], field))


@pytest.mark.parametrize("kind", ["ekf", "none"])
def test_delay_is_predicted_over(three_link, kind):
    """A 30 ms computation delay on the nominal 3-link loop: the plant gets the previous input
    for 30 ms of every sample and the controller starts from the state predicted over it
    (through the filter, or from the measurement itself); it converges within 0.5 s of the
    loop without a delay."""
    est = EstimatorOptions(kind=kind, delay=0.03)
    res = run_closed_loop(ClosedLoopConfig.for_model(three_link, estimator=est), three_link)
    assert res.converged
    np.testing.assert_allclose(res.delays, 0.03)
    plain = run_closed_loop(ClosedLoopConfig.for_model(three_link), three_link)
    assert abs(res.convergence_time_s - plain.convergence_time_s) <= 0.5


# -- refusals -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "arm, est, message",
    [
        ("two", dict(disturbance="input", measure="velocity"), "disturbance is not detectable"),
        ("two", dict(disturbance="input", measure="q1"), "n_d <= n_y"),
        ("ur5", dict(measure="velocity"), "state is not detectable"),
    ],
)
def test_undetectable_measurement_refused(arm, est, message):
    """Velocities cannot tell a torque offset from a position offset; one position cannot
    show two offsets; the UR5's base joint (no gravity on it) drifts unseen in velocities."""
    from arm_sqp.model.robots import load_robot

    model = Arm.from_urdf() if arm == "two" else load_robot("ur5")
    cfg = ClosedLoopConfig.for_model(model, estimator=EstimatorOptions(kind="ekf", **est))
    with pytest.raises(InputError, match=message):
        EstimatingController(build_controller(cfg, model), cfg.estimator, cfg.x0, 1e-3)


def test_detectable_measurements_accepted():
    """Positions alone show the disturbance; velocities alone show the report's arm at its
    upright goal (gravity ties the positions to the velocities there)."""
    arm = Arm.from_urdf()
    for est in (dict(disturbance="input", measure="position"), dict(measure="velocity"),
                dict(disturbance="input", measure="q1,q2,dq2")):  # fmt: skip
        cfg = ClosedLoopConfig.for_model(arm, estimator=EstimatorOptions(kind="ekf", **est))
        EstimatingController(build_controller(cfg, arm), cfg.estimator, cfg.x0, 1e-3)


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(q_std=0.0), "positive standard deviation"),
        (dict(r_std=-1e-3), "positive standard deviation"),
        (dict(process_cov=[1.0, 1.0, -1e-6, 1.0, 1.0, 1.0]), "positive definite"),
        (dict(measurement_cov=[[1.0, 2.0], [2.0, 1.0]]), "positive definite"),
        (dict(measurement_cov=[[1.0, 0.5], [0.0, 1.0]]), "symmetric"),
        (dict(delay=-0.01), "delay"),
        (dict(kind="kalman"), "unknown estimator"),
        (dict(measure="q0"), "unknown measurement"),
    ],
)
def test_bad_estimator_options_refused(kw, message):
    with pytest.raises(InputError, match=message):
        EstimatorOptions(**{"kind": "ekf", **kw})


def test_covariance_sizes_checked():
    est = EstimatorOptions(kind="ekf", disturbance="input", process_cov=[1.0] * 4)
    with pytest.raises(InputError, match="process_cov has size 4, but this loop's filter has 6"):
        covariances(est, 2, 4, np.array([1000.0, 1000.0]), 1e-3)
    W, V, P0 = covariances(EKF_INPUT, 2, 2, np.array([1000.0, np.inf]), 1e-3)
    np.testing.assert_allclose(np.sqrt(np.diag(W)), [1e-5, 1e-5, 1e-4, 1e-4, 0.1, 1e-4])
    np.testing.assert_allclose(V, np.eye(2) * 1e-6)
    np.testing.assert_allclose(np.sqrt(np.diag(P0))[4:], [100.0, 0.1])


def test_without_an_estimator_nothing_changes():
    """The report's setting: no estimator, no delay; the loop never builds the wrapper."""
    cfg = ClosedLoopConfig()
    assert not cfg.estimator.active
    res = run_closed_loop(ClosedLoopConfig(max_samples=5))
    assert res.estimates is None and res.disturbance_estimates is None


# -- the command line -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "extra, message",
    [
        (["--estimator", "ekf", "--disturbance", "input", "--measure", "velocity"],
         "disturbance is not detectable from --measure velocity"),
        (["--estimator", "ekf", "--disturbance", "input", "--measure", "q2"], "n_d <= n_y"),
        (["--disturbance", "input"], "needs an estimator"),
        (["--measure", "position"], "needs an estimator"),
        (["--estimator", "ekf", "--process-std", "1e-5,0,1e-4"], "positive standard deviation"),
        (["--estimator", "ekf", "--measurement-std", "0"], "positive standard deviation"),
        (["--estimator", "ekf", "--process-std", "1e-5,1e-4"], "--process-std takes 3 numbers"),
        (["--process-std", "1e-5,1e-4,1e-4"], "--estimator ekf"),
        (["--estimator", "ekf", "--delay", "0.1"], "below the sampling time"),
        (["--estimator", "ekf", "--delay", "soon"], "--delay"),
        (["--estimator", "ekf", "--measure", "dq7"], "the arm has 2 joints"),
    ],
)  # fmt: skip
def test_cli_bad_estimator_input_one_line_exit_2(capsys, extra, message):
    from cli_helpers import run_main

    code, out, err = run_main(capsys, "closed-loop", "--max-samples", "3", *extra)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("arm-sqp: error:") and message in err, err


def test_cli_estimator_json_and_figures(capsys, tmp_path):
    from cli_helpers import last_json, run_main

    code, out, err = run_main(
        capsys, "closed-loop", "--urdf", str(THREE_LINK), "--scenario", "mismatch",
        "--estimator", "ekf", "--disturbance", "input", "--measure", "position",
        "--plot", str(tmp_path), "--json",
    )  # fmt: skip
    assert code == 0, err
    est = last_json(out)["estimator"]
    assert est["kind"] == "ekf" and est["measure"] == "position"
    assert est["final_estimate_error"] < 1e-3
    np.testing.assert_allclose(est["final_disturbance"], est["final_model_error"],
                               atol=2e-3 * np.abs(est["final_model_error"]).max())  # fmt: skip
    for name in ("estimate.png", "disturbance.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_figures_need_an_estimator():
    from arm_sqp.viz.plots_estimation import plot_disturbance, plot_estimate

    res = run_closed_loop(ClosedLoopConfig(max_samples=3))
    for plot in (plot_estimate, plot_disturbance):
        with pytest.raises(InputError, match="--estimator ekf"):
            plot(res)


def test_sweep_inputs_by_dotted_name():
    """``estimator.<field>`` is a sweep input like ``rti.<field>``: fixed in the base, drawn
    as a parameter; a bad value is refused when the plan is made, before anything runs."""
    from arm_sqp.sweep.spec import SweepSpec, apply_values, base_config, plan_runs

    spec = SweepSpec(
        base={"scenario": "mismatch", "estimator.kind": "ekf", "estimator.disturbance": "input"},
        params={"estimator.d_std": "loguniform(1e-5, 1e-3)",
                "estimator.measure": "choice(state, position)"},
        runs=6,
    )  # fmt: skip
    base = base_config(spec)
    assert base.estimator.kind == "ekf" and base.estimator.disturbance == "input"
    for run in plan_runs(spec, base):
        est = apply_values(base, run.values).estimator
        assert est.kind == "ekf" and 1e-5 <= est.d_std <= 1e-3
        assert est.d_std == run.values["estimator.d_std"]
        assert est.measure == run.values["estimator.measure"] in ("state", "position")
    bad = SweepSpec(base={"estimator.kind": "kalman"})
    with pytest.raises(InputError, match="unknown estimator 'kalman'"):
        base_config(bad)
