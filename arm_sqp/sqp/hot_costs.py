"""The QP's ``P`` and ``q`` for the RTI hot path when the only nonlinear cost terms are frame
position targets (:class:`~arm_sqp.ocp.terms.FramePositionCost`, ``ee_goal_ocp``'s costs).

The subproblem's Hessian is ``D H D`` and its gradient ``D (grad f(z) - H z)``
(:mod:`arm_sqp.sqp.subproblem`).  Split the costs into the linear terms (state, input,
terminal state) and the frame targets.  For the linear ones ``H`` is constant and
``grad f(z) - H z`` does not depend on ``z`` (it is their gradient at ``z = 0``): both are
made once.  A frame target ``r = p(q_k) - t`` adds, on the positions of its node only,
``H_qq = 2 J' W J`` and ``grad - H z = 2 J' W (r - J q_k)``.  So per iterate: one kinematics
call on every node, a few batched products of ``(K, 3, nq)`` arrays and two scatters into
copies of the constant values -- instead of every term's residual, gradient and block and the
assembly of all blocks.  Equal to the general assembly to rounding (``grad - H z`` is summed
in another order); ``tests/test_riccati_path_rows.py`` holds them to 1e-12.  Where a C
compiler is there, :mod:`arm_sqp.sqp.term_kernel` does the same per iterate in one compiled
call (this class gives it the constant values and the places, and is its numpy fallback and
reference in ``tests/test_term_kernel.py``).
"""

from __future__ import annotations

import numpy as np

from ..ocp.terms import FramePositionCost


class HotCosts:
    """``(Px, q)`` of the scaled subproblem at ``z`` for ``sub`` (a
    :class:`~arm_sqp.sqp.subproblem.Subproblem` at fixed final time whose nonlinear cost terms
    are all frame-position targets: :meth:`applies`)."""

    def __init__(self, sub) -> None:
        ms, costs = sub.ms, sub.ms.costs
        self.ms, self.costs = ms, costs
        N, nq = ms.N, ms.model.nq
        self.nq = nq
        self.targets = [t for t in costs.terms if type(t) is FramePositionCost]
        self.cols = [costs.frames.index(t.frame) for t in self.targets]
        # the linear terms: blocks and gradient at z = 0 (their grad - H z at every z)
        _, grad0, (Hs, Hf) = costs.value_gradient(np.zeros(ms.nz), linear_only=True)
        self.P0 = ms.hessian_values(Hs, Hf) * sub._P_scale
        self.q0 = grad0 * sub.D
        # where each stage's (and the final node's) position block sits in P's CSC data
        where = np.empty(len(ms._P_perm), dtype=np.int64)
        where[ms._P_perm] = np.arange(len(ms._P_perm))
        iu_, ju_ = ms._triu_stage
        ia, ja = ms._triu_final
        self.iq, self.jq = np.triu_indices(nq)
        n_stage = len(iu_)
        stage_slot = {(i, j): s for s, (i, j) in enumerate(zip(iu_, ju_, strict=True))}
        final_slot = {(i, j): s for s, (i, j) in enumerate(zip(ia, ja, strict=True))}
        pos = np.empty((N + 1, len(self.iq)), dtype=np.int64)
        for c, (i, j) in enumerate(zip(self.iq, self.jq, strict=True)):
            pos[:N, c] = where[np.arange(N) * n_stage + stage_slot[(i, j)]]
            pos[N, c] = where[N * n_stage + final_slot[(i, j)]]
        self.pos = pos
        self.scale = sub._P_scale[pos]
        self.iz = ms.ix[:, :nq]  # (the positions of every node; D = 1 there)
        self.Dq = sub.D[self.iz]

    @staticmethod
    def applies(ms) -> bool:
        """Fixed final time and every nonlinear cost term a frame-position target."""
        return not ms.free_time and all(
            t.linear or type(t) is FramePositionCost for t in ms.costs.terms
        )

    def values(self, z: np.ndarray, kin) -> tuple[np.ndarray, np.ndarray]:
        """``(Px, q)`` at ``z`` from ``kin``, the costs' ``node_kinematics(z)``."""
        ms, nq = self.ms, self.nq
        N = ms.N
        Q = z[self.iz]  # (N+1, nq)
        Hq = np.zeros((N + 1, nq, nq))
        gq = np.zeros((N + 1, nq))
        for t, c in zip(self.targets, self.cols, strict=True):
            nodes = slice(None, N) if t.stage == "running" else slice(N, None)
            J = kin[1][nodes, c]  # (K, 3, nq)
            JW = np.matmul(J.transpose(0, 2, 1), 2.0 * t.weight)  # (K, nq, 3)
            e = kin[0][nodes, c] - t.target - np.matmul(J, Q[nodes, :, None])[:, :, 0]
            Hq[nodes] += np.matmul(JW, J)
            gq[nodes] += np.matmul(JW, e[:, :, None])[:, :, 0]
        Px = self.P0.copy()
        Px[self.pos] += Hq[:, self.iq, self.jq] * self.scale
        q = self.q0.copy()
        q[self.iz] += gq * self.Dq
        return Px, q
