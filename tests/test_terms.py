"""Cost and constraint terms: derivatives against finite differences, the Gauss-Newton Hessian
against ``2 J' W J`` formed here, its change between iterates, path constraints through slacks,
and the errors of bad terms."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm, load_robot
from arm_sqp.errors import InputError, ProblemError
from arm_sqp.ocp import OCP, ee_goal_ocp, make_ocp
from arm_sqp.ocp.terms import (
    FinalTimeCost,
    FramePositionCost,
    FrameVelocityCost,
    HalfSpace,
    InputCost,
    JointBounds,
    KeepOutSphere,
    StateCost,
    TerminalConstraint,
    TerminalStateCost,
)
from arm_sqp.ocp.transcription import MultipleShooting
from arm_sqp.sqp import SQPOptions, SQPSolver
from fd import central_difference

X0 = np.array([-1.0, 0.0, 0.0, 0.0])  # the tip at (1.08, 0, -1.68) [m]
TARGET = np.array([1.5, 0.0, 0.8])
SPHERE = KeepOutSphere((1.55, 0.0, -0.45), 0.35)  # on the straight tip path and the arc


@pytest.fixture(scope="module")
def two_link() -> Arm:
    return Arm.from_urdf()


@pytest.fixture(scope="module")
def ur5() -> Arm:
    return load_robot("ur5")


def _ocp(model, **kw) -> OCP:
    nq = model.nq
    x0 = np.concatenate([np.linspace(-0.4, 0.5, nq), np.zeros(nq)])
    return OCP(model, x0=x0, x_goal=x0, N=4, h=0.05, **kw)


def _cost_terms(model):
    p = model.frame_position(np.zeros(model.nq))
    W = np.array([[3.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]])
    return [
        StateCost(np.linspace(1, 2, model.nx), np.full(model.nx, 0.1)),
        InputCost(0.5, np.full(model.nu, 2.0)),
        TerminalStateCost(7.0),
        FramePositionCost(p + 0.1, W, stage="terminal"),
        FramePositionCost(p - 0.2, 2.0, frame=model.frame_names[-2], stage="running"),
        FrameVelocityCost(W),
    ]


@pytest.mark.parametrize("robot", ["two_link", "ur5"])
def test_every_term_residual_and_jacobian_match_finite_differences(robot, request):
    model = request.getfixturevalue(robot)
    ocp = _ocp(model)
    ctx = ocp.term_context()
    rng = np.random.default_rng(3)
    K = 3
    X = rng.uniform(-1, 1, (K, model.nx))
    U = rng.uniform(-5, 5, (K, model.nu))
    for raw in _cost_terms(model):
        term = raw.bind(ctx)
        Uk = U if term.stage == "running" else None
        Jx, Ju = term.jacobian(ctx, X, Uk)
        r, Jx2, _ = term.linearize(ctx, X, Uk)
        np.testing.assert_array_equal(r, term.residual(ctx, X, Uk))
        np.testing.assert_allclose(Jx2, Jx, rtol=0, atol=0)
        for k in range(K):

            def of_x(x, k=k, term=term, Uk=Uk):
                return term.residual(ctx, x[None], None if Uk is None else Uk[k : k + 1])[0]

            fd = central_difference(of_x, X[k])
            np.testing.assert_allclose(Jx[k], fd, atol=1e-7, err_msg=term.name)
            if Uk is not None:
                fdu = central_difference(
                    lambda u, k=k, t=term: t.residual(ctx, X[k : k + 1], u[None])[0], U[k]
                )
                got = np.zeros_like(fdu) if Ju is None else Ju[k]
                np.testing.assert_allclose(got, fdu, atol=1e-7, err_msg=term.name)
    frames = [model.ee_frame, model.frame_names[-3]]
    for raw in (
        KeepOutSphere((0.1, -0.2, 0.3), 0.05, frames),
        HalfSpace((1.0, 2.0, 2.0), -0.4, frames),
    ):
        term = raw.bind(ctx)
        g, J = term.value(ctx, X), term.jacobian(ctx, X)
        assert g.shape == (K, 2) and J.shape == (K, 2, model.nx)
        np.testing.assert_allclose(
            -g, term.signed_distance(model, X[:, : model.nq]), rtol=0, atol=0
        )
        for k in range(K):
            fd = central_difference(lambda x, t=term: t.value(ctx, x[None])[0], X[k])
            np.testing.assert_allclose(J[k], fd, atol=1e-7, err_msg=term.name)


def test_half_space_is_the_signed_distance_to_its_plane(two_link):
    ctx = _ocp(two_link).term_context()
    floor = HalfSpace((0.0, 0.0, 2.0), 1.0).bind(ctx)  # z >= 0.5 after normalising
    q = np.array([[0.3, 0.2]])
    z = two_link.frame_position(q[0])[2]
    np.testing.assert_allclose(floor.signed_distance(two_link, q)[0, 0], z - 0.5, atol=1e-15)


def _gn_by_hand(ms, z):
    """``sum over terms of 2 J' W J`` per stage, with J from finite differences of each
    term's residual over the stage variables (not the terms' Jacobians)."""
    ocp, ctx = ms.ocp, ms.ocp.term_context()
    X, U = z[ms.ix], z[ms.iu]
    nx, nu = ms.nx, ms.nu
    Hs = np.zeros((ms.N, nx + nu, nx + nu))
    Hf = np.zeros((nx, nx))
    for t in ocp.cost_terms():
        if t.stage == "running":
            for k in range(ms.N):
                J = central_difference(
                    lambda w, t=t: t.residual(ctx, w[None, :nx], w[None, nx:])[0],
                    np.concatenate([X[k], U[k]]),
                )
                Hs[k] += 2 * J.T @ t.weight @ J
        elif t.stage == "terminal":
            J = central_difference(lambda x, t=t: t.residual(ctx, x[None], None)[0], X[-1])
            Hf += 2 * J.T @ t.weight @ J
    return Hs, Hf


def test_gauss_newton_hessian_and_gradient_against_independent_forms(ur5):
    ocp = _ocp(ur5, Q=2.0, R=0.3, P=5.0, costs=_cost_terms(ur5))
    ms = MultipleShooting(ocp)
    assert not ms.constant_hessian
    rng = np.random.default_rng(5)
    z = ms.pack(rng.uniform(-1, 1, (ms.N + 1, ms.nx)), rng.uniform(-3, 3, (ms.N, ms.nu)))
    f, grad, (Hs, Hf) = ms.costs.value_gradient(z)
    Hs_ref, Hf_ref = _gn_by_hand(ms, z)
    scale = np.abs(Hs_ref).max()
    np.testing.assert_allclose(Hs, Hs_ref, atol=1e-6 * scale)
    np.testing.assert_allclose(Hf, Hf_ref, atol=1e-6 * scale)
    fd = central_difference(ms.objective, z)
    np.testing.assert_allclose(grad, fd, atol=1e-6 * np.abs(fd).max())
    assert f == ms.objective(z)
    ctx = ocp.term_context()
    X, U = z[ms.ix], z[ms.iu]
    by_term = sum(
        t.cost(ctx, X[:-1], U) if t.stage == "running" else t.cost(ctx, X[-1:])
        for t in ocp.cost_terms()
    )
    np.testing.assert_allclose(f, by_term, rtol=1e-13)


def test_nonlinear_hessian_changes_between_iterates_and_is_pushed(two_link):
    ocp = ee_goal_ocp(two_link, TARGET, x0=X0, N=20)
    ms = MultipleShooting(ocp)
    assert not ms.constant_hessian
    z0 = ms.initial_guess()
    z1 = z0.copy()
    z1[ms.ix[1:, 1]] += 0.3  # (the elbow: J'J of a planar arm does not depend on q1)
    H0, H1 = ms.objective_hessian_blocks(z0), ms.objective_hessian_blocks(z1)
    assert np.abs(H0[0] - H1[0]).max() > 1.0  # [N m^-2 ...] the frame target's blocks moved
    # in a solve every iteration pushes its own P (not the constant-Hessian shortcut)
    solver = SQPSolver(ocp, SQPOptions(hessian="gauss-newton"))
    pushed = []
    update = solver.backend.update

    def spy(**kw):
        if kw.get("Px") is not None:
            pushed.append(np.array(kw["Px"]))
        return update(**kw)

    solver.backend.update = spy
    res = solver.solve()
    assert res.status == "converged"
    assert not solver.subproblem.gauss_newton_loaded  # (no constant Hessian kept)
    assert len(pushed) >= 2 and np.abs(pushed[0] - pushed[1]).max() > 0


def test_quadratic_terms_keep_the_constant_hessian_hot_path(two_link):
    ocp = make_ocp("terminal-penalty", two_link)
    ms = MultipleShooting(ocp)
    assert ms.constant_hessian and ms.ng == 0
    Hs, Hf = ms.objective_hessian_blocks()
    np.testing.assert_array_equal(Hs[:, :4, :4], np.broadcast_to(2 * ocp.Q, (ocp.N, 4, 4)))
    np.testing.assert_array_equal(Hf, 2 * ocp.P)
    solver = SQPSolver(ocp)
    res = solver.solve()
    assert res.status == "converged" and solver.subproblem.gauss_newton_hot_path


@pytest.mark.parametrize("name", ["terminal-constraint", "terminal-penalty", "energy-time"])
def test_presets_equal_the_same_problem_written_with_terms(two_link, name):
    preset = make_ocp(name, two_link)
    terms = [
        StateCost(preset.Q) if np.any(preset.Q) else None,
        InputCost(preset.R, preset.u_ref) if np.any(preset.R) else None,
        TerminalStateCost(preset.P) if np.any(preset.P) else None,
        FinalTimeCost(preset.w_T) if preset.free_time else None,
    ]
    explicit = preset.with_options(
        Q=0.0, R=0.0, P=0.0, w_T=0.0, costs=tuple(t for t in terms if t is not None)
    )
    a, b = MultipleShooting(preset), MultipleShooting(explicit)
    z = a.initial_guess() + 0.01
    fa, ga, Ha = a.costs.value_gradient(z)
    fb, gb, Hb = b.costs.value_gradient(z)
    assert fa == fb
    np.testing.assert_array_equal(ga, gb)
    np.testing.assert_array_equal(Ha[0], Hb[0])
    if name != "energy-time":  # (the free-time solve takes 41 iterations: once is enough)
        ra = SQPSolver(preset).solve()
        rb = SQPSolver(explicit).solve()
        assert ra.objective == rb.objective and np.array_equal(ra.z, rb.z)


def test_sphere_obstacle_in_the_straight_path_is_kept_out_of(two_link):
    free = ee_goal_ocp(two_link, TARGET, x0=X0)
    blocked = free.with_options(constraints=(SPHERE,))
    ctx = free.term_context()
    sphere = SPHERE.bind(ctx)
    r_free = SQPSolver(free).solve()
    assert r_free.status == "converged"
    # without it the end effector passes through the sphere: the constraint matters
    assert sphere.signed_distance(two_link, r_free.X[:, :2]).min() < -0.1
    solver = SQPSolver(blocked)
    res = solver.solve()
    assert res.status == "converged", res.message
    dist = sphere.signed_distance(two_link, res.X[:, :2])
    assert dist.min() >= -1e-6
    assert dist[1:].min() < 1e-6  # it is active: the path touches the sphere
    ms = solver.ms
    assert ms.ng == 1 and solver.subproblem.layout.ng == 1  # the stage-wise path takes it
    slack = res.z[ms.i_s][:, 0]
    np.testing.assert_allclose(slack, dist[1:, 0], atol=1e-8)  # g + s = 0 with s >= 0
    assert np.linalg.norm(two_link.frame_position(res.X[-1, :2]) - TARGET) < 1e-2
    again = solver.solve()
    assert again.objective == res.objective and np.array_equal(again.z, res.z)


def test_guess_slacks_are_the_clipped_negative_constraint(two_link):
    ocp = ee_goal_ocp(two_link, TARGET, x0=X0, obstacles=(SPHERE,), floor=-1.9)
    ms = MultipleShooting(ocp)
    z = ms.initial_guess()
    g = ms.path.value(z[ms.ix[1:]])
    np.testing.assert_array_equal(z[ms.i_s], np.maximum(0.0, -g))
    c = ms.constraints(z)[ms.path_row0 :].reshape(ms.N, ms.ng)
    np.testing.assert_allclose(c, np.maximum(g, 0.0), atol=1e-15)
    assert ms.path.names() == ["sphere:ee", "floor:ee"]
    lin = ms.linearize(z)
    A = ms.A.copy()
    A.data = lin.jac_values
    rows = A.toarray()[ms.path_row0 :]
    fd = central_difference(lambda w: ms.constraints(w)[ms.path_row0 :], z)
    np.testing.assert_allclose(rows, fd, atol=1e-7)


def _closed_loop(ocp, samples: int = 12):
    from arm_sqp.mpc import Plant, RTIController

    ctrl = RTIController(ocp)
    ctrl.initialize(ocp.x0)
    plant = Plant(ocp.model, ocp.x0, dt=ocp.h)
    x, inputs, paths = ocp.x0, [], []
    for _ in range(samples):
        fb = ctrl.feedback(x)
        assert fb.fallback == ""
        x = plant.step(fb.u_plan)
        inputs.append(fb.u_plan.copy())
        paths.append(plant.last_path.copy())
        ctrl.shift()
        ctrl.prepare()
    return np.array(inputs), np.concatenate(paths)


def test_rti_with_terms_equal_on_compiled_and_interpreted_dynamics(two_link):
    ocp = ee_goal_ocp(two_link, TARGET, x0=X0, N=30, obstacles=(SPHERE,))
    U_c, path = _closed_loop(ocp)
    U_i, _ = _closed_loop(ocp.with_options(dynamics="interpreted"))
    np.testing.assert_allclose(U_c, U_i, rtol=0, atol=1e-8)
    dist = SPHERE.bind(ocp.term_context()).signed_distance(two_link, path[:, :2])
    assert dist.min() >= -1e-3
    U_again, _ = _closed_loop(ocp)
    np.testing.assert_array_equal(U_again, U_c)


def test_rti_hot_path_with_a_nonlinear_hessian_equals_the_general_path(two_link, monkeypatch):
    from arm_sqp.sqp.subproblem import Subproblem

    ocp = ee_goal_ocp(two_link, TARGET, x0=X0, N=30)
    hot, _ = _closed_loop(ocp)
    used = []
    real = Subproblem.prepare_gauss_newton
    monkeypatch.setattr(
        Subproblem, "prepare_gauss_newton", lambda *a, **k: used.append(1) or real(*a, **k)
    )
    again, _ = _closed_loop(ocp)
    np.testing.assert_array_equal(again, hot)
    assert len(used) >= 12  # every preparation took it (with the frame target's P and q)
    monkeypatch.setattr(Subproblem, "gauss_newton_hot_path", property(lambda self: False))
    general, _ = _closed_loop(ocp)
    np.testing.assert_allclose(hot, general, rtol=0, atol=1e-8)


def test_bad_terms_are_refused_with_their_names(two_link):
    def ocp(**kw):
        return ee_goal_ocp(two_link, TARGET, x0=X0, q_goal=(1.0, 0.8), **kw)

    with pytest.raises(ProblemError, match="no frame 'gripper'"):
        ocp(costs=(FramePositionCost(TARGET, frame="gripper"),))
    with pytest.raises(ProblemError, match="needs a free final time"):
        ocp(costs=(FinalTimeCost(1.0),))
    with pytest.raises(ProblemError, match="'obstacle'.*start x0 is inside"):
        ocp(obstacles=((1.1, 0.0, -1.6, 0.2),))
    with pytest.raises(ProblemError, match="'floor'.*start x0 is inside"):
        ocp(floor=-1.0)
    with pytest.raises(ProblemError, match="target .* is inside path constraint 'obstacle'"):
        ocp(obstacles=((1.5, 0.0, 0.7, 0.2),))
    with pytest.raises(InputError, match="must be symmetric"):
        ocp(costs=(FramePositionCost(TARGET, [[1, 2, 0], [0, 1, 0], [0, 0, 1]]),))
    with pytest.raises(InputError, match="positive semi-definite"):
        ocp(costs=(FramePositionCost(TARGET, np.diag([1.0, -1.0, 1.0])),))
    with pytest.raises(InputError, match="finite"):
        ocp(costs=(FramePositionCost(TARGET, np.nan),))
    with pytest.raises(InputError, match=r"weight state \(Q\) must be"):
        ocp(costs=(StateCost(np.eye(3)),))
    with pytest.raises(InputError, match="stage must be one of"):
        ocp(costs=(FramePositionCost(TARGET, stage="final"),))
    with pytest.raises(InputError, match="radius must be positive"):
        ocp(obstacles=(KeepOutSphere((0, 0, 5), -1.0),))
    with pytest.raises(InputError, match="normal must not be zero"):
        ocp(constraints=(HalfSpace((0, 0, 0), 0.0),))
    with pytest.raises(InputError, match="given by the OCP's fields"):
        ocp(constraints=(TerminalConstraint(np.zeros(4)),))
    with pytest.raises(InputError, match="must hold CostTerm"):
        ocp(costs=("target",))
    with pytest.raises(InputError, match="must hold PathConstraint"):
        ocp(constraints=(StateCost(1.0),))
    with pytest.raises(ProblemError, match="residual"):
        FinalTimeCost(1.0).residual(None, np.zeros((1, 4)))


def test_constraint_terms_list_the_bounds_and_terminal_rows(two_link):
    ocp = make_ocp("terminal-constraint", two_link, constraints=(HalfSpace((0, 0, 1), -5.0),))
    kinds = [t.kind for t in ocp.constraint_terms()]
    assert kinds == ["bounds", "terminal", "path"]
    bounds = ocp.constraint_terms()[0]
    assert isinstance(bounds, JointBounds) and bounds.violation(ocp.x0, np.zeros(2)) == 0.0
    assert [t.name for t in ocp.cost_terms()] == ["state", "input"]
