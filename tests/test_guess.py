"""The default initial guesses on the compiled path against the interpreted (Pinocchio) path.

The compiled kernel computes the tracking rollout of :func:`arm_sqp.ocp.guess.tracking_rollout`
in one call (inverse dynamics from the generated ``M`` and ``b``) and the gravity of the
straight-line guess for all nodes at once; Pinocchio's ``rnea`` and
``computeGeneralizedGravity``, one node at a time, are the reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.dynamics.compiled import CompiledKernel
from arm_sqp.model.robots import load_robot
from arm_sqp.ocp import REPORT_GOAL, REPORT_X0, guess, make_ocp
from arm_sqp.ocp.transcription import MultipleShooting
from compiler_check import HAVE_CC

pytestmark = pytest.mark.skipif(not HAVE_CC, reason="no C compiler: the compiled path is off")

UR5_START = np.r_[0.3, -1.2, 1.0, -0.4, 0.5, 0.2, np.zeros(6)]
UR5_GOAL = np.r_[1.4, -0.6, 0.3, -1.3, -0.6, 1.1, np.zeros(6)]
ARMS = {
    "two-link": (Arm.from_urdf, REPORT_X0, REPORT_GOAL),
    "ur5": (lambda: load_robot("ur5"), UR5_START, UR5_GOAL),
}
PROBLEMS = {  # (12) and (20): fixed and free final time
    "terminal-constraint": dict(integrator="rk4", N=60, h=0.05),
    "min-time": dict(integrator="heun", N=40),
}


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.fixture(scope="module", params=list(ARMS))
def arm_case(request):
    make, x0, goal = ARMS[request.param]
    return request.param, make(), x0, goal


def transcriptions(arm, x0, goal, problem: str):
    """The same OCP on the compiled and on the interpreted model path."""
    kw = dict(PROBLEMS[problem], x0=x0, x_goal=goal)
    fast = MultipleShooting(make_ocp(problem, arm, **kw))
    slow = MultipleShooting(make_ocp(problem, arm, dynamics="interpreted", **kw))
    assert isinstance(fast.kernel, CompiledKernel), fast.kernel.note
    assert not hasattr(slow.kernel, "tracking_rollout")
    return fast, slow


@pytest.mark.parametrize("problem", list(PROBLEMS))
def test_compiled_guesses_equal_the_interpreted_ones(arm_case, problem) -> None:
    name, arm, x0, goal = arm_case
    fast, slow = transcriptions(arm, x0, goal, problem)
    line_fast, line_slow = fast.initial_guess(), slow.initial_guess()
    assert rel_err(line_fast, line_slow) < 1e-12, name
    z_fast = guess.initial_guess(fast, "rollout")
    z_slow = guess.initial_guess(slow, "rollout")
    assert not np.array_equal(z_slow, line_slow)  # a rollout, not the line it falls back to
    assert rel_err(z_fast, z_slow) < 1e-12, (name, rel_err(z_fast, z_slow))
    # the rollout follows the dynamics (Pinocchio's, independently of the kernel) and its
    # inputs are the tracking law's (Pinocchio's rnea), clipped
    X, U, _ = slow.unpack(z_fast)
    h = slow.interval_lengths(z_fast)
    ocp = slow.ocp
    Xs = np.clip(slow.kernel.step(X[:-1], U, h), ocp.x_lower, ocp.x_upper)
    assert rel_err(Xs, X[1:]) < 1e-12
    Q_ref = slow.unpack(line_slow)[0][:, : arm.nq]
    kp, kd = guess.ROLLOUT_OMEGA**2, 2 * guess.ROLLOUT_ZETA * guess.ROLLOUT_OMEGA
    q, v = X[:-1, : arm.nq], X[:-1, arm.nq :]
    tau = [arm.inverse_dynamics(*s) for s in zip(q, v, kp * (Q_ref[1:] - q) - kd * v, strict=True)]
    assert rel_err(np.clip(tau, ocp.u_lower, ocp.u_upper), U) < 1e-12


def test_batched_gravity_is_pinocchios(arm_case) -> None:
    name, arm, _, _ = arm_case
    kernel = MultipleShooting(make_ocp("terminal-penalty", arm, **_ends(arm_case))).kernel
    rng = np.random.default_rng(1)
    Q = rng.uniform(-3.0, 3.0, (25, arm.nq))
    G = kernel.gravity(Q)
    assert G.shape == (25, arm.nq)
    assert rel_err(G, np.array([arm.gravity(q) for q in Q])) < 1e-12, name


def _ends(arm_case) -> dict:
    return dict(x0=arm_case[2], x_goal=arm_case[3])


@pytest.mark.parametrize(
    "change",
    ["none", "tight velocity box", "tight torque box", "small stray bound", "huge gains"],
)
def test_compiled_rollout_clips_and_gives_up_as_the_python_loop(arm_case, change) -> None:
    """The same clipping and the same abandoning (``None``) on both paths."""
    name, arm, x0, goal = arm_case
    fast, _ = transcriptions(arm, x0, goal, "terminal-constraint")
    ocp = fast.ocp
    Q_ref = fast.unpack(fast.initial_guess())[0][:, : arm.nq]
    h = fast.interval_lengths(fast.initial_guess())
    kp, kd, bound = 9.0, 2.0, 1.0 + float(np.max(np.abs(Q_ref[-1] - Q_ref[0])))
    u_b, x_b = (ocp.u_lower, ocp.u_upper), (ocp.x_lower, ocp.x_upper)
    nq = arm.nq

    def args(u_b, x_b, bound, kp, kd):
        return (x0, Q_ref, h, kp, kd, u_b, x_b, bound)

    if change == "tight velocity box":
        vmax = np.r_[np.full(nq, np.inf), np.full(nq, 0.2)]
        x_b = (np.maximum(ocp.x_lower, -vmax), np.minimum(ocp.x_upper, vmax))
    elif change == "tight torque box":
        # enough to hold every pose of the line, not to follow it without clipping
        X, U = fast.kernel.tracking_rollout(*args(u_b, x_b, bound, kp, kd))
        G = np.array([arm.gravity(q) for q in X[:-1, :nq]])
        hold = np.max(np.abs(G), axis=0) + 0.5 * np.max(np.abs(U - G), axis=0)
        u_b = (-hold, hold)
    elif change == "small stray bound":
        bound = 1e-3
    elif change == "huge gains":
        kp, kd = 1e12, 1e6  # unbounded torques: the explicit step blows up to inf / NaN
        u_b = (np.full(nq, -np.inf), np.full(nq, np.inf))
        x_b = (np.full(2 * nq, -np.inf), np.full(2 * nq, np.inf))
    got = fast.kernel.tracking_rollout(*args(u_b, x_b, bound, kp, kd))
    want = guess.rollout_interpreted(fast, *args(u_b, x_b, bound, kp, kd))
    if change in ("small stray bound", "huge gains"):
        assert got is None and want is None
        return
    assert got is not None and want is not None
    for a, b in zip(got, want, strict=True):
        assert rel_err(a, b) < 1e-12, (name, change)
    if change == "tight velocity box":
        assert np.max(np.abs(got[0][:, nq:])) == pytest.approx(0.2)  # the box was hit
    if change == "tight torque box":
        assert np.any(np.abs(got[1]) == u_b[1])
