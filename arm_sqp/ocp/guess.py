"""Initial guesses of the SQP (:attr:`arm_sqp.sqp.SQPOptions.initial_guess`).

* ``"line"`` -- :meth:`~arm_sqp.ocp.transcription.MultipleShooting.initial_guess`: the straight
  line in state space from start to goal at rest, inputs compensating gravity along it.  Its
  nodes do not follow the dynamics (zero velocities between distinct positions).
* ``"rollout"`` (default) -- the arm simulated under a computed-torque PD law (gravity and
  Coriolis compensated) that tracks that line,
  ``u_k = G(q_k) + C(q_k, dq_k) dq_k + B(q_k) (w^2 (q_ref,k+1 - q_k) - 2 zeta w dq_k)``
  clipped into the input bounds, with ``w = 3`` rad/s and ``zeta = 1/3`` (the same law for
  any arm: the gains are those of the unit-inertia system, multiplied by the mass matrix).
  The guess then satisfies the dynamics exactly (up to the state boxes, which clip it), and
  only the terminal condition is violated.  A rollout that strays from the line by more than
  the move itself plus 1 rad is replaced by the line.

Where it is computed: on the compiled model path
(:class:`~arm_sqp.dynamics.compiled.CompiledKernel`)
the whole rollout is one call of generated C (``arm_track`` of :mod:`arm_sqp.dynamics.c_step`: the
inverse dynamics ``tau = M(q) a + b(q, v)`` from the generated ``M`` and ``b``, the clipping,
the OCP's own step and the give-up test, node after node), and the line's gravity inputs one
batched call (``arm_gravity``): 0.03-0.05 ms for the two-link arm at N = 60 against 1.3 ms
for the loop over nodes in Python.  Otherwise (interpreted dynamics, the closed-form model,
no C compiler) :func:`rollout_interpreted` runs the same law with the model's
``_inverse_dynamics`` (Pinocchio's ``rnea``) and the transcription's step kernel per node;
``tests/test_guess.py`` holds the two against each other to 1e-12 on the two-link arm and the
UR5.

Why the rollout is the default: on random two-link tasks (``benchmarks/bench_random_tasks.py``)
the SQP from the straight line ends in another basin than IPOPT more often (its first full
steps throw it there); from the rollout it reaches IPOPT's minimum on more tasks.  The numbers,
and a counterexample (the 6 s horizon of (16)), are in the README under "Initial guess".

* ``"swing"`` -- swings through the poses of least potential energy (:func:`swing_guesses`):
  the same tracking law follows the reference that goes from the start to a via pose
  (reached at the middle node) and on to the goal, in one period of the slowest small
  oscillation about the low pose (4.9 s for the report's arm; clipped into ``tf_bounds``;
  free time only: a fixed horizon keeps its own).  The low poses are those a descent of the
  potential energy reaches from the start and from the goal (:func:`low_poses`); for the
  two-link arm ``q1 = -pi/2`` or ``3 pi/2``, ``q2 = 0`` (mod 2 pi).  Each low pose gives
  a swing through it and a *folded* swing through :func:`folded_pose`, the low pose with
  one later joint turned by half a turn where that is still an equilibrium (two-link: the
  first link hanging, the second pointing up, ``q2 = +-pi``), which swings with less
  inertia.  An arm that gravity does not move (no positive oscillation frequency at the
  pose) has none, and ``"swing"`` is then the rollout.
* ``"multistart"`` -- the rollout and the folded swings, screened and the best one solved
  to the end (:func:`arm_sqp.sqp.multistart.solve_starts`).
* ``"auto"`` (the default of :class:`~arm_sqp.sqp.SQPOptions`) -- ``"multistart"`` for a
  free-time problem with an input cost (the energy-time problem (22)), the rollout
  otherwise (:func:`guess_kind`).

Why swings, and why folded: on the energy-time problem (22) the minima IPOPT finds from the
straight line use gravity as a pendulum does (141 of 200 random tasks of
``bench_random_tasks.py --seed 1`` pass below ``q1 = -pi/2``; energies 2-5x lower than
moves that hold the arm up), often with the elbow folded (``q2`` near ``pi`` in the
swing), and a dynamically consistent guess that does not swing -- the rollout -- keeps the
SQP (and IPOPT itself, started there) in a basin that does not.  Which starts: replayed on
those 200 tasks with every start's iterations recorded, the best of rollout, swings and
folded swings solved to the end matches or beats IPOPT on 198 tasks; screened for 5
iterations on 194, and the rollout with the folded swings alone also on 194 at 0.7x the
screening time of all of them; for minimum time (20) swings do not pay (three starts
solved to the end: 188 of 200 against the rollout's 185, at 3x the time), hence ``"auto"``.
The numbers are in the README under "Initial guess".
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .transcription import MultipleShooting

GUESSES = ("auto", "rollout", "line", "swing", "multistart")
ROLLOUT_OMEGA = 3.0  # [rad/s] natural frequency of the tracking law
ROLLOUT_ZETA = 1.0 / 3.0  # damping ratio of the tracking law


LOW_POSE_STEPS = 100  # descent steps at most (each halved until V decreases)
LOW_POSE_STEP = 0.5  # [rad] longest descent step in any joint
LOW_POSE_TOL = 1e-9  # [rad] the descent stops when its step is below this
SAME_POSE = 1e-3  # [rad] low poses closer than this (every joint) are the same


def guess_kind(ocp, kind: str) -> str:
    """``kind`` with ``"auto"`` resolved: ``"multistart"`` for a free-time OCP whose
    objective has an input (energy) cost, where swings find lower minima (module docstring),
    ``"rollout"`` otherwise (fixed time, and minimum time, where they do not pay)."""
    if kind != "auto":
        return kind
    return "multistart" if ocp.free_time and has_input_cost(ocp) else "rollout"


def has_input_cost(ocp) -> bool:
    """Whether the objective of ``ocp`` has an input (energy) cost term."""
    from .terms import InputCost

    return any(isinstance(term, InputCost) for term in ocp.cost_terms())


def initial_guess(ms: MultipleShooting, kind: str = "rollout") -> np.ndarray:
    """The decision vector of guess ``kind`` (see the module docstring) for ``ms``; for
    ``"swing"`` and ``"multistart"`` the first of :func:`initial_guesses`."""
    return initial_guesses(ms, kind)[0][1]


def initial_guesses(ms: MultipleShooting, kind: str = "rollout") -> list[tuple[str, np.ndarray]]:
    """``(label, z)`` of every start of guess ``kind``: one for ``"line"`` and ``"rollout"``,
    every swing for ``"swing"`` (the rollout where there is none), the rollout and then the
    folded swings for ``"multistart"``.  Labels: ``line``, ``rollout``, ``swing@(q...)``,
    ``fold@(q...)``."""
    if kind not in GUESSES:
        raise InputError(f"initial guess must be one of {', '.join(GUESSES)}, got {kind!r}")
    kind = guess_kind(ms.ocp, kind)
    line = ms.initial_guess()
    if kind == "line":
        return [("line", line)]
    rollout = [("rollout", tracking_rollout(ms, line))]
    if kind == "rollout":
        return rollout
    swings = swing_guesses(ms)
    if kind == "swing":
        return swings or rollout
    return rollout + [(label, z) for label, z in swings if label.startswith("fold")]


def low_poses(model, starts, lower, upper) -> list[np.ndarray]:
    """The distinct poses of least potential energy that a descent of the potential energy
    ``V(q)``, kept inside ``[lower, upper]``, reaches from each of ``starts``.

    Each step is Newton's on ``V`` (gradient ``G``, Hessian ``dG/dq``: ``model.gravity_derivative``)
    where that Hessian is positive definite, else the gravity flow's ``-B^-1 G`` (steepest
    descent in the inertia metric); its length is halved until ``V``
    decreases.  A joint at a bound that gravity pushes against is held there and the step
    runs on the others (their blocks of the Hessian or of ``B``).  Steps are at most
    ``LOW_POSE_STEP`` long in every joint, so the descent ends at the low pose the flow
    reaches, not one 2 pi further on; about 2 ms a start for the two-link arm (the flow alone
    took hundreds of steps, 47 ms a task)."""
    nq = model.nq
    zero = np.zeros(nq)

    def potential(q):
        return float(model.energy(np.concatenate([q, zero])))

    poses: list[np.ndarray] = []
    for q0 in starts:
        q = np.clip(np.array(q0, dtype=float), lower, upper)
        v = potential(q)
        for _ in range(LOW_POSE_STEPS):
            g = model.gravity(q)
            free = ~(((q <= lower) & (g > 0)) | ((q >= upper) & (g < 0)))
            if not free.any():
                break
            ix = np.ix_(free, free)
            d = np.zeros(nq)
            try:
                L = np.linalg.cholesky(model.gravity_derivative(q)[ix])
                d[free] = -np.linalg.solve(L.T, np.linalg.solve(L, g[free]))
            except np.linalg.LinAlgError:  # not convex here: the gravity flow's direction
                d[free] = -np.linalg.solve(model.mass_matrix(q)[ix], g[free])
            # (at most LOW_POSE_STEP rad per joint: a full Newton step from far away can jump
            # over the nearest low pose to one 2 pi further on, which is as low)
            step, moved = min(1.0, LOW_POSE_STEP / max(float(np.max(np.abs(d))), 1e-300)), 0.0
            while step > 1e-12:
                q_new = np.clip(q + step * d, lower, upper)
                v_new = potential(q_new)
                if v_new < v:
                    moved = float(np.max(np.abs(q_new - q)))
                    q, v = q_new, v_new
                    break
                step *= 0.5
            if moved < LOW_POSE_TOL:
                break
        if not any(np.max(np.abs(q - p)) < SAME_POSE for p in poses):
            poses.append(q)
    return poses


def slowest_period(model, q: np.ndarray) -> float | None:
    """Period [s] of the slowest small oscillation about the pose ``q`` (``2 pi / omega``,
    ``omega^2`` the least positive eigenvalue of ``B^-1 dG/dq``, ``model.gravity_derivative``);
    ``None`` when no mode oscillates (gravity does not restore the pose)."""
    K = model.gravity_derivative(q)
    w2 = np.linalg.eigvals(np.linalg.solve(model.mass_matrix(q), K)).real
    w2 = w2[w2 > 1e-9]
    return None if w2.size == 0 else float(2 * np.pi / np.sqrt(w2.min()))


def folded_pose(model, q_low: np.ndarray, q_start: np.ndarray, lower, upper):
    """``q_low`` with one joint after the first turned by half a turn (towards ``q_start``'s
    side) where that pose is still an equilibrium of gravity (``|G|`` at most 1e-6 of the
    gravity torque half a radian away from ``q_low`` in every joint) and inside the bounds;
    of those, the one of least inertia ``trace B``.  ``None`` when there is none.  For the two-link
    arm: the first link hanging, the second pointing up (``q2 = q2_low +- pi``)."""
    best, best_inertia = None, np.inf
    scale = max(1.0, float(np.max(np.abs(model.gravity(q_low + 0.5)))))
    for j in range(1, model.nq):
        q = np.array(q_low, dtype=float)
        q[j] += np.pi if q_start[j] >= q_low[j] else -np.pi
        if np.any(q < lower) or np.any(q > upper):
            continue
        if float(np.max(np.abs(model.gravity(q)))) > 1e-6 * scale:
            continue
        inertia = float(np.trace(model.mass_matrix(q)))
        if inertia < best_inertia:
            best, best_inertia = q, inertia
    return best


def low_pose_periods(ms: MultipleShooting) -> list[tuple[np.ndarray, float | None]]:
    """``(pose, period)`` of every low pose of the start and the goal (:func:`low_poses`),
    the period :func:`slowest_period` (``None``: gravity does not restore the pose)."""
    nq, ocp = ms.model.nq, ms.ocp
    lows = low_poses(ms.model, (ms.x0[:nq], ocp.x_goal[:nq]), ocp.x_lower[:nq], ocp.x_upper[:nq])
    return [(q, slowest_period(ms.model, q)) for q in lows]


def swing_period(poses) -> float | None:
    """The longest period of :func:`low_pose_periods` ``poses``; ``None`` when gravity
    restores none of them."""
    periods = [p for _, p in poses if p is not None]
    return max(periods) if periods else None


def swing_guesses(ms: MultipleShooting, poses=None) -> list[tuple[str, np.ndarray]]:
    """The ``"swing"`` guesses (see the module docstring): per low pose of the start and the
    goal, the swing through it and, where there is one, the folded swing through
    :func:`folded_pose`; an empty list when gravity restores none of the poses.  ``poses``:
    :func:`low_pose_periods` of ``ms`` when already made."""
    ocp, model, nq = ms.ocp, ms.model, ms.model.nq
    q0, qg = ms.x0[:nq], ocp.x_goal[:nq]
    lower, upper = ocp.x_lower[:nq], ocp.x_upper[:nq]
    s = np.linspace(0.0, 1.0, ms.N + 1)
    out = []

    def through(kind: str, q_via: np.ndarray, period: float) -> None:
        X = np.zeros((ms.N + 1, ms.nx))
        for j in range(nq):
            X[:, j] = np.interp(s, (0.0, 0.5, 1.0), (q0[j], q_via[j], qg[j]))
        tf = float(np.clip(period, *ocp.tf_bounds)) if ms.free_time else None
        reference = ms.pack(np.clip(X, ocp.x_lower, ocp.x_upper), np.zeros((ms.N, ms.nu)), tf)
        label = kind + "@(" + ", ".join(f"{v:.3f}" for v in q_via) + ")"
        out.append((label, tracking_rollout(ms, reference)))

    poses = low_pose_periods(ms) if poses is None else poses
    for q_low, period in poses:
        if period is not None:
            through("swing", q_low, period)
    for q_low, period in poses:
        q_fold = None if period is None else folded_pose(model, q_low, q0, lower, upper)
        if q_fold is not None:
            through("fold", q_fold, period)  # (the low pose's period: see the module doc)
    return out


def tracking_rollout(
    ms: MultipleShooting,
    reference: np.ndarray,
    omega: float = ROLLOUT_OMEGA,
    zeta: float = ROLLOUT_ZETA,
) -> np.ndarray:
    """Simulate from ``ms.x0`` a PD law with gravity compensation tracking ``reference``'s
    positions; returns the decision vector (``t_f`` and interval lengths of ``reference``).

    One compiled call where the transcription's kernel has one (see the module docstring),
    else :func:`rollout_interpreted`."""
    ocp, nq = ms.ocp, ms.model.nq
    X_ref, _, tf = ms.unpack(reference)
    Q_ref = np.ascontiguousarray(X_ref[:, :nq])
    h = ms.interval_lengths(reference)
    kp, kd = omega**2, 2.0 * zeta * omega
    # (a safeguard: a rollout straying farther from the line than the move itself plus 1 rad,
    # e.g. where the input bounds cannot hold the arm, is abandoned for the line)
    bound = 1.0 + float(np.max(np.abs(Q_ref[-1] - Q_ref[0])))
    args = (ms.x0, Q_ref, h, kp, kd, (ocp.u_lower, ocp.u_upper), (ocp.x_lower, ocp.x_upper), bound)
    track = getattr(ms.kernel, "tracking_rollout", None)
    out = track(*args) if track is not None else rollout_interpreted(ms, *args)
    if out is None:
        return reference  # the law does not hold this arm on the line: keep the line
    return ms.pack(*out, tf if ms.free_time else None)


def rollout_interpreted(ms: MultipleShooting, x0, Q_ref, h, kp, kd, u_bounds, x_bounds, bound):
    """The rollout of :func:`tracking_rollout` one interval at a time in Python: the model's
    inverse dynamics and the transcription's step kernel per interval.  Returns ``(X, U)``, or
    ``None`` where a state is not finite or strays farther than ``bound`` from ``Q_ref``."""
    model, nq = ms.model, ms.model.nq
    X = np.empty((ms.N + 1, ms.nx))
    U = np.empty((ms.N, ms.nu))
    x = np.array(x0, dtype=float)
    X[0] = x
    # one-row buffers reused by every step (the step kernel then skips its argument checks)
    xb, ub, hb, fb = np.empty((1, ms.nx)), np.empty((1, ms.nu)), np.empty(1), np.empty((1, ms.nx))
    for k in range(ms.N):
        q, dq = x[:nq], x[nq:]
        acc = kp * (Q_ref[k + 1] - q) - kd * dq
        tau = model._inverse_dynamics(q, dq, acc)  # G + C dq + B acc
        u = np.clip(tau, *u_bounds)
        xb[0], ub[0], hb[0] = x, u, h[k]
        x = ms.kernel.step(xb, ub, hb, out=fb)[0]  # the OCP's own step
        x = np.clip(x, *x_bounds)
        if not np.all(np.isfinite(x)) or np.max(np.abs(x[:nq] - Q_ref[k + 1])) > bound:
            return None
        U[k], X[k + 1] = u, x
    return X, U
