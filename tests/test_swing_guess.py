"""The swing guesses (:func:`arm_sqp.ocp.guess.swing_guesses`) and the multi-start solve.

The low poses are checked against a brute-force minimum of the potential energy and the arm's
forward kinematics, the oscillation period against a simulated free swing of the closed-form
model, and the multi-start result against separate solves from each of its starts.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from arm_sqp import Arm, LagrangianArm
from arm_sqp.errors import InputError
from arm_sqp.ocp import guess, make_ocp
from arm_sqp.ocp.transcription import MultipleShooting
from arm_sqp.sqp import SQPOptions, SQPSolver

# an energy-time (22) task of bench_random_tasks.py --seed 1 (task 103) where the rollout
# ends at 2.06e7 and IPOPT (from the straight line) at 5.74e6
SWING_START = np.r_[2.95, 1.359, 0.0, 0.0]
SWING_GOAL = np.r_[2.208, -2.703, 0.0, 0.0]


@pytest.fixture(scope="module")
def arm():
    return Arm.from_urdf()


def test_low_poses_are_the_least_potential_energy(arm) -> None:
    """From any start the gravity flow ends where the potential energy is least: both links
    hanging, the tip 2 m below the shoulder (forward kinematics), the energy the minimum of a
    grid over the whole torus."""
    lo, hi = np.full(2, -10 * np.pi), np.full(2, 10 * np.pi)
    starts = [np.r_[2.95, 1.36], np.r_[-2.0, 2.8], np.r_[0.3, -0.4]]
    poses = guess.low_poses(arm, starts, lo, hi)
    q = np.linspace(-np.pi, np.pi, 181)
    grid = min(float(arm.energy(np.r_[a, b, 0.0, 0.0])) for a in q for b in q)
    for pose in poses:
        tip = arm.end_effector(pose)
        assert np.allclose(tip, [0.0, 0.0, -2.0], atol=1e-6)  # gravity along -z
        assert float(arm.energy(np.r_[pose, 0.0, 0.0])) <= grid + 1e-9
    # the start at q1 = 2.95 flows down to q1 = 3 pi / 2, not to -pi / 2
    assert abs(poses[0][0] - 1.5 * np.pi) < 1e-6
    # distinct poses only (the last start flows to -pi/2, 0: a second pose)
    assert len(poses) == len({tuple(np.round(p, 3)) for p in poses})


def test_low_poses_stay_in_the_bounds(arm) -> None:
    lo, hi = np.r_[0.0, -1.0], np.r_[1.0, 1.0]
    pose = guess.low_poses(arm, [np.r_[0.5, 0.2]], lo, hi)[0]
    assert np.all(pose >= lo) and np.all(pose <= hi)
    # the least potential energy in the box, by brute force over it
    grid = min(
        float(arm.energy(np.r_[a, b, 0.0, 0.0]))
        for a in np.linspace(*[lo[0], hi[0]], 101)
        for b in np.linspace(*[lo[1], hi[1]], 101)
    )
    assert float(arm.energy(np.r_[pose, 0.0, 0.0])) <= grid + 1e-9


def test_slowest_period_is_that_of_a_free_swing() -> None:
    """The period against the closed-form model (eq. 8) swinging freely from a small
    displacement along its slowest mode, integrated by scipy."""
    model = LagrangianArm.exact()
    q_low = np.r_[-np.pi / 2, 0.0]
    period = guess.slowest_period(model, q_low)
    eps = 1e-5
    dG = [
        (model.gravity(q_low + eps * e) - model.gravity(q_low - eps * e)) / (2 * eps)
        for e in np.eye(2)
    ]
    K = np.column_stack(dG)
    w2, V = np.linalg.eig(np.linalg.solve(model.mass_matrix(q_low), K))
    mode = V[:, np.argmin(w2.real)].real
    x0 = np.r_[q_low + 1e-3 * mode / np.max(np.abs(mode)), 0.0, 0.0]
    sol = solve_ivp(
        lambda t, x: model.dynamics(x, np.zeros(2)), (0, 3 * period), x0, rtol=1e-11, atol=1e-13,
        dense_output=True, max_step=period / 200,
    )  # fmt: skip
    t = np.linspace(0, 3 * period, 30001)
    s = mode @ (sol.sol(t)[:2] - q_low[:, None])
    up = t[1:][(s[:-1] < 0) & (s[1:] >= 0)]  # upward zero crossings
    measured = float(np.mean(np.diff(up)))
    assert abs(measured - period) < 2e-3 * period
    assert 4.0 < period < 6.0  # the report's arm: 4.9 s


class _Weightless:
    """A model whose gravity torque is zero everywhere (a horizontal planar arm)."""

    nq = 2

    def mass_matrix(self, q):
        return np.eye(2)

    def gravity(self, q):
        return np.zeros(2)

    def gravity_derivative(self, q):
        return np.zeros((2, 2))

    def energy(self, x):
        return 0.0


def test_no_swing_without_restoring_gravity() -> None:
    assert guess.slowest_period(_Weightless(), np.zeros(2)) is None
    start = np.r_[0.3, -0.2]
    pose = guess.low_poses(_Weightless(), [start], np.full(2, -3.0), np.full(2, 3.0))[0]
    assert np.array_equal(pose, start)  # no flow: the start itself, which gets no swing


def test_swing_guesses_follow_the_dynamics(arm) -> None:
    ocp = make_ocp("energy-time", arm, integrator="heun", N=100, x0=SWING_START, x_goal=SWING_GOAL)
    ms = MultipleShooting(ocp)
    swings = guess.swing_guesses(ms)
    labels = [label for label, _ in guess.initial_guesses(ms, "multistart")]
    assert labels == ["rollout"] + [label for label, _ in swings if label.startswith("fold")]
    kinds = [label.split("@")[0] for label, _ in swings]
    assert kinds.count("swing") >= 1 and kinds.count("fold") == kinds.count("swing")
    period = guess.slowest_period(arm, np.r_[1.5 * np.pi, 0.0])
    for label, z in swings:
        X, U, tf = ms.unpack(z)
        assert tf == pytest.approx(period, rel=1e-6)
        c = ms.constraints(z)
        # the nodes follow the dynamics; only the terminal rows (last nx) are violated
        assert np.max(np.abs(c[: -ms.nx])) < 1e-9, label
        assert np.max(np.abs(c[-ms.nx :])) > 1e-3
        assert np.all(np.abs(U) <= 1000.0 + 1e-9)
    # the first swing passes close to the pose it swings through, at the middle node
    X = ms.unpack(swings[0][1])[0]
    assert np.max(np.abs(X[50, :2] - np.r_[1.5 * np.pi, 0.0])) < 0.5


def test_multistart_without_screening_keeps_the_best_converged_start(arm) -> None:
    """``multistart_screen=0``: the least objective of separate solves from every start, and
    here a swing's: below the rollout's minimum, at the goal when simulated."""
    ocp = make_ocp("energy-time", arm, integrator="heun", N=100, x0=SWING_START, x_goal=SWING_GOAL)
    solver = SQPSolver(ocp, SQPOptions(initial_guess="multistart", multistart_screen=0))
    res = solver.solve()
    starts = guess.initial_guesses(solver.ms, "multistart")
    assert [s["guess"] for s in res.starts] == [label for label, _ in starts]
    separate = [SQPSolver(ocp).solve(z) for _, z in starts]
    for entry, other in zip(res.starts, separate, strict=True):
        assert entry["status"] == other.status
        assert entry["objective"] == pytest.approx(other.objective, rel=1e-12)
    best = min(r.objective for r in separate if r.converged)
    assert res.converged and res.objective == pytest.approx(best, rel=1e-12)
    assert [s["chosen"] for s in res.starts].count(True) == 1
    assert res.starts[0]["objective"] > 2 * res.objective  # the rollout's basin is far worse
    assert np.max(np.abs(res.x_final_simulated - SWING_GOAL)) < 1e-6
    assert res.timings["total"] >= sum(s["time_s"] for s in res.starts)
    again = solver.solve()  # the same solver again: the same starts, the same result
    assert again.objective == res.objective
    assert [s["objective"] for s in again.starts] == [s["objective"] for s in res.starts]


@pytest.mark.parametrize("screen", [3, 5])
def test_screened_multistart_is_the_solve_from_the_best_screened_start(arm, screen) -> None:
    """With screening, the starts ranked after ``screen`` iterations (recomputed here by
    separate solves with ``max_iter=screen``) and the result identical to the best-ranked
    start's solve continued from there."""
    ocp = make_ocp("energy-time", arm, integrator="heun", N=100, x0=SWING_START, x_goal=SWING_GOAL)
    res = SQPSolver(ocp, SQPOptions(initial_guess="multistart", multistart_screen=screen)).solve()
    starts = guess.initial_guesses(MultipleShooting(ocp), "multistart")
    short = [SQPSolver(ocp, SQPOptions(max_iter=screen)).solve(z) for _, z in starts]
    ranked = [r.objective if r.status in ("converged", "max_iter") else np.inf for r in short]
    chosen = int(np.argmin(ranked))
    assert [s["chosen"] for s in res.starts].index(True) == chosen
    for entry, other in zip(res.starts, short, strict=True):
        assert entry["objective"] == pytest.approx(other.objective, rel=1e-12)
        assert entry["status"] == ("screened" if other.status == "max_iter" else other.status)
    # the chosen start continued from its screened iterate and multipliers
    cont = SQPSolver(ocp, SQPOptions(max_iter=SQPOptions().max_iter - screen))
    rest = cont.solve(short[chosen].z, short[chosen].y_eq, short[chosen].y_box)
    assert res.status == rest.status and res.iterations == screen + rest.iterations
    assert np.array_equal(res.z, rest.z)
    assert [e.iteration for e in res.log] == list(range(res.iterations + 1))
    assert res.converged and res.objective < 0.5 * res.starts[0]["objective"]


def test_swing_and_unknown_guess_names(arm) -> None:
    with pytest.raises(InputError, match="initial_guess"):
        SQPOptions(initial_guess="swinging")
    ms = MultipleShooting(make_ocp("terminal-constraint", arm, N=20))
    with pytest.raises(InputError, match="initial guess"):
        guess.initial_guesses(ms, "bogus")
