"""The pieces of an SQP iteration that :class:`~arm_sqp.sqp.solver.SQPSolver` composes: the
QP's Hessian (Gauss-Newton or the convexified Lagrangian, plus the terminal inequalities'
curvature), the softened first stage of a stiff terminal weight, the Newton polish on the
active set, the first warm start off the bounds and the KKT residuals.  The mathematical choices
are described in :mod:`arm_sqp.sqp.solver`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..ocp.transcription import Linearization
from .convexify import clip_eigenvalues
from .result import SQPResult

NEWTON_POLISH_STEPS = 40
"""Active-set corrections the Newton polish of the Lagrangian Hessian may take (a Riccati
correction costs tens of microseconds; see :meth:`SQPSteps._newton_on_active_set`)."""


class SQPSteps:
    """Mixin of :class:`~arm_sqp.sqp.solver.SQPSolver` (uses its ``ms``, ``D``, ``options``,
    ``subproblem``, ``backend``)."""

    # -- QP assembly ------------------------------------------------------------------------
    def _hessian(self, z, lin: Linearization, y_eq):
        """``(H_stage, H_final)`` for the QP and, with the exact Hessian, the unconvexified
        Lagrangian Hessian as a second pair (``None`` otherwise).

        Where the costs give the inputs no curvature (minimum time), the QP's blocks leave out
        the input rows and columns of the dynamics' curvature before they are convexified.
        The arm is affine in its torques (``qdd = B^-1 (u - C - G)``), so that curvature in
        the inputs is only the integrator's ``O(h^2)`` (1e-9 to 1e-7 on the scaled diagonal
        for the two-link arm), but the state-input coupling is not small, and clipping a
        block's eigenvalues turns it into input curvature of 1e-4 to 2e-3: a proximal term
        that lets a bang-bang input move only a little per iteration.  The SQP then crawled
        towards the switching structure, 70 to 320 iterations at ``t_f`` 1e-6 to 5e-6 above
        IPOPT's when the stationarity test stopped it.  Without those rows the QP can move an
        input from bound to bound: on the 200 (20) tasks of ``benchmarks/bench_random_tasks.py
        --seed 1`` (from the rollout) median 8 SQP iterations instead of 14.5, IPOPT's t_f or
        a lower one on 189 instead of 185.  With an input cost (the other problems) the
        block is convexified whole, as before: dropping the coupling there stalled an
        energy-time (22) task at step lengths 1/64 (task 26, ``max_iter``).
        """
        Hs, Hf = lin.hessian  # Gauss-Newton blocks of the cost terms at z
        ms = self.ms
        if ms.nt:  # the convex terminal inequalities' curvature, in either Hessian
            Hf = Hf + ms.terminal_curvature(z, y_eq)
        if not self.exact:
            return (Hs, Hf), None
        C = ms.constraint_hessian_blocks(z, ms.continuity_multipliers(y_eq), lin)
        # the final block (na <= nb) rides in the stage blocks' batch, padded with an
        # identity (one eigh call per iteration; the padding's eigenvalues 1 are its own)
        N, nb, na = ms.N, ms.nb, ms.na
        H = np.zeros((N + 1, nb, nb))
        # the Newton polish's Hessian is all of it; the convexified QP's drops the input rows
        # and columns of the dynamics' curvature where the costs give the inputs none (see
        # _convexify)
        full = Hs + C
        if np.any(Hs[:, na:, na:]):
            H[:N] = full
        else:
            H[:N, :na, :na] = C[:, :na, :na]
            H[:N] += Hs
        Hs = full
        H[N, :na, :na] = Hf
        H[N, na:, na:] = np.eye(nb - na)
        d = np.ones((N + 1, nb))
        d[:N] = self.D[: N * nb].reshape(N, nb)
        d[N, :na] = self.D[N * nb : N * nb + na]
        H = self._convexify(H, d)
        return (H[:N], H[N, :na, :na]), (Hs, Hf)

    def _convexify(self, H: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Clip the eigenvalues of each block ``H[k]`` in the scaled variables (``d[k]`` the
        scale of its variables) at ``regularization`` (compiled, numpy's ``eigh`` without a
        compiler: :func:`arm_sqp.sqp.convexify.clip_eigenvalues`)."""
        return clip_eigenvalues(H, d, self.options.regularization)

    def _qp_values(self, z, lin: Linearization, Hs, Hf):
        return self.subproblem.values(z, lin, (Hs, Hf))

    def _load_qp(self, Px, q, Ax, b_eq) -> None:
        # the Gauss-Newton Hessian is constant and pushed once (see Subproblem.push)
        self.subproblem.push(Px, q, Ax, b_eq, gauss_newton=not self.exact)

    def _continuation_stage(self, p_max: float) -> SQPResult:
        """Solve with the terminal weight scaled to ``terminal_continuation`` (a warm start).

        With ``P = 1e8`` the first QP steps from the straight-line guess chase the terminal
        state with extreme torques and land in poor local minima (objective 483934 instead of
        IPOPT's 28403.9 on the mismatched closed-loop problem); a softer terminal weight first
        keeps the iterates in the basin that IPOPT's interior-point path finds.
        """
        opts = self.options
        scale = opts.terminal_continuation / p_max
        soft = self.ocp.with_options(P=self.ocp.P * scale)
        stage = replace(
            opts,
            terminal_continuation=None,
            hessian="exact",
            max_iter=opts.continuation_iterations,
            verbose=False,
        )
        softened = type(self)(soft, stage)
        softened.ms.set_initial_state(self.ms.x0)  # the start this solve has, not ocp.x0
        return softened.solve()

    def _newton_on_active_set(self, z, lin: Linearization, H_exact, qp):
        """``(d, y_eq, y_box)`` of the exact-Hessian KKT system on ``qp``'s active set.

        The Newton QP's ``(Px, q)`` stay in ``self._newton_qp`` for the step's second-order
        correction (:meth:`_newton_correction`).  Up to :data:`NEWTON_POLISH_STEPS`
        active-set corrections: with the polish's default 8, the Newton step of a min-time
        (20) task of ``bench_random_tasks.py --seed 1`` (task 86) failed to settle for 25
        iterations and the solve crawled linearly on the convexified steps (40 iterations,
        t_f 1.4e-6 above IPOPT's); with 40 it settled from iteration 5 and converged in 8 at
        IPOPT's t_f.
        """
        Hs, Hf = H_exact
        Px, q, _, _ = self.subproblem.values(z, lin, (Hs, Hf), rows=False)
        self._newton_qp = (Px, q)
        out = self.backend.polish_with(Px, q, qp.x, qp.y_box, NEWTON_POLISH_STEPS)
        if out is None:
            return None
        x, y_eq, y_box, _ = out
        return x * self.D - z, y_eq, y_box / self.D

    def _newton_correction(self, z, y_box):
        """The second-order correction of a Newton step: the Newton QP of
        :meth:`_newton_on_active_set` (exact Hessian, same active-set polish) with the
        constraint right-hand side already moved by the caller, from the step's point
        ``z`` and multipliers ``y_box`` (unscaled).  Returns the corrected point (unscaled)
        or ``None``."""
        Px, q = self._newton_qp
        out = self.backend.polish_with(Px, q, z / self.D, y_box * self.D, NEWTON_POLISH_STEPS)
        return None if out is None else out[0] * self.D

    def _search(self, *args, **kwargs):
        """:meth:`_line_search`, its first trial point (the full step) linearised at once and
        kept for the next iterate (:meth:`MultipleShooting.merit_terms`)."""
        self.ms.linearize_next_merit()
        try:
            return self._line_search(*args, **kwargs)
        finally:
            self.ms.linearize_next_merit(False)

    def _off_the_bounds(self, w: np.ndarray) -> np.ndarray:
        """``w`` (scaled) with every entry on or within ``1e-6`` of its box's width of a bound
        moved that far inside: the warm start of the first QP, whose active set is then
        guessed empty (see the module docstring)."""
        lb, ub = self._lb_s, self._ub_s
        eps = 1e-6 * np.where(np.isfinite(ub - lb), ub - lb, 1.0)
        return np.minimum(np.maximum(w, lb + eps), ub - eps)

    # -- residuals --------------------------------------------------------------------------
    def _residuals(self, z, lin: Linearization, y_eq, y_box) -> tuple[float, float, float]:
        """KKT residuals at ``z``; bound multipliers are first projected (see module doc)."""
        ms, D = self.ms, self.D
        c = lin.constraints
        primal = float(np.abs(c).max()) if c.size else 0.0
        # distance (scaled) to the bound each multiplier pushes on; keep a multiplier only where
        # that bound is active, so a wrong-signed or stray dual shows up in stationarity
        dist = np.where(y_box > 0, ms.ub - z, z - ms.lb) / D
        active = dist <= self.options.active_tol
        kept = np.where(active, y_box, 0.0)
        At = self._At
        At.data = lin.jac_values
        At_y = At @ y_eq
        r = lin.gradient + At_y + kept
        scale = max(1.0, float(np.abs(lin.gradient).max()))
        stat = float(np.abs(r).max()) / scale
        # (where a multiplier is kept its distance is finite; elsewhere the product is 0)
        comp = float((np.abs(kept) * np.where(active, dist * D, 0.0)).max(initial=0.0)) / scale
        return primal, stat, comp

    # -- main loop --------------------------------------------------------------------------
