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
"""

from __future__ import annotations

import numpy as np

from .transcription import MultipleShooting

GUESSES = ("line", "rollout")
ROLLOUT_OMEGA = 3.0  # [rad/s] natural frequency of the tracking law
ROLLOUT_ZETA = 1.0 / 3.0  # damping ratio of the tracking law


def initial_guess(ms: MultipleShooting, kind: str = "rollout") -> np.ndarray:
    """The decision vector of guess ``kind`` (see the module docstring) for ``ms``."""
    line = ms.initial_guess()
    if kind == "line":
        return line
    return tracking_rollout(ms, line)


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
