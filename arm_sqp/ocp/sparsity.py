"""Sparsity patterns and bounds of the multiple-shooting transcription
(:class:`~arm_sqp.ocp.transcription.MultipleShooting`): built once per transcription, so that a
linearisation only computes values, in the order of these patterns."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def _csc_with_order(rows, cols, shape) -> tuple[sp.csc_matrix, np.ndarray]:
    """CSC matrix of the pattern and ``perm`` such that ``csc.data = values[perm]``."""
    ids = np.arange(1, len(rows) + 1, dtype=float)
    mat = sp.csc_matrix((ids, (rows, cols)), shape=shape)
    mat.sort_indices()
    perm = mat.data.astype(np.int64) - 1
    if len(perm) != len(rows):
        raise AssertionError("duplicate entries in a sparsity pattern")
    return mat, perm


def build_patterns(ms) -> None:
    """The sparsity patterns of ``A`` (equality rows) and of the upper-triangular Hessian,
    with the CSC orders of their values, on ``ms`` (:class:`MultipleShooting`)."""
    N, nx, nu, na, nb = ms.N, ms.nx, ms.nu, ms.na, ms.nb
    rows, cols, const = [], [], []
    # variable entries first, stage by stage: -Fx, -Fu, -Ft (values change every iterate);
    # one row of these (N, .) arrays per interval, flattened in that order
    R = nx + np.arange(N)[:, None] * na + np.arange(nx)  # continuity rows of interval k
    r_blocks = [np.repeat(R, nx, axis=1), np.repeat(R, nu, axis=1)]
    c_blocks = [np.tile(ms.ix[:N], (1, nx)), np.tile(ms.iu, (1, nx))]
    if ms.free_time:
        r_blocks.append(R)
        c_blocks.append(np.repeat(ms.iT[:N, None], nx, axis=1))
    rows.append(np.concatenate(r_blocks, axis=1).reshape(-1))
    cols.append(np.concatenate(c_blocks, axis=1).reshape(-1))
    ms.n_var_entries = len(rows[0])

    # constant entries: identity on x_0, +I on x_{k+1}, T rows, terminal identity
    def add_const(r, c, v):
        rows.append(np.asarray(r))
        cols.append(np.asarray(c))
        const.append(np.broadcast_to(np.asarray(v, dtype=float), np.shape(r)))

    add_const(np.arange(nx), ms.ix[0], 1.0)
    if ms.free_time:  # per interval: +I on x_{k+1}, then -1 on T_k and +1 on T_{k+1}
        rt = R[:, -1:] + 1
        r_k = np.concatenate([R, rt, rt], axis=1)
        c_k = np.concatenate([ms.ix[1:], ms.iT[:N, None], ms.iT[1:, None]], axis=1)
        v_k = np.concatenate([np.ones((N, nx)), -np.ones((N, 1)), np.ones((N, 1))], axis=1)
        add_const(r_k.reshape(-1), c_k.reshape(-1), v_k.reshape(-1))
    else:
        add_const(R.reshape(-1), ms.ix[1:].reshape(-1), 1.0)
    if ms.ocp.terminal_constraint:
        r0 = nx + ms.n_cont
        add_const(r0 + np.arange(nx), ms.ix[N], 1.0)
    ng, nt = ms.ng, ms.nt
    if nt:  # g_T(x_N) + s_T: +I on its slacks (constant entries come before variable ones)
        add_const(ms.term_row0 + np.arange(nt), ms.i_t, 1.0)
    if ng:  # g(x_k) + s_k: +I on the slacks, then the dense dg/dx_k blocks (variable)
        add_const(ms.path_row0 + np.arange(N * ng), ms.i_s.reshape(-1), 1.0)
        r = ms.path_row0 + np.arange(N * ng).reshape(N, ng)
        rows.append(np.repeat(r, nx, axis=1).reshape(-1))
        cols.append(np.tile(ms.ix[1:], (1, ng)).reshape(-1))
    if nt:  # the dense dg_T/dx_N block (variable), after the path blocks
        rows.append(np.repeat(ms.term_row0 + np.arange(nt), nx))
        cols.append(np.tile(ms.ix[N], nt))
    n_const = int(sum(len(c) for c in const))
    start = ms.n_var_entries + n_const
    ms._path_entries = slice(start, start + N * ng * nx)
    ms._term_entries = slice(start + N * ng * nx, None)
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
    ms.A, ms._A_perm = _csc_with_order(rows_a, cols_a, (ms.neq, ms.nz))
    ms._A_const = np.concatenate(const)
    ms.A_cols = cols_a[ms._A_perm]  # column of each CSC entry (for scaling)
    ms.A_rows = rows_a[ms._A_perm]
    ms._A_vals = np.zeros(len(rows_a))
    ms._A_vals[ms.n_var_entries : ms.n_var_entries + n_const] = ms._A_const

    # Hessian: dense upper triangle of every stage block (x, T, u) and of the final node
    iu_, ju_ = np.triu_indices(nb)
    ia, ja = np.triu_indices(na)
    base = np.arange(N)[:, None] * nb
    prow_a = np.concatenate([(base + iu_).reshape(-1), N * nb + ia])
    pcol_a = np.concatenate([(base + ju_).reshape(-1), N * nb + ja])
    ms.P, ms._P_perm = _csc_with_order(prow_a, pcol_a, (ms.nz, ms.nz))
    ms.P_rows = prow_a[ms._P_perm]
    ms.P_cols = pcol_a[ms._P_perm]
    ms._triu_stage = (iu_, ju_)
    ms._triu_final = (ia, ja)


def build_bounds(ms) -> None:
    """The box bounds ``ms.lb``, ``ms.ub`` of every variable (see the comments for the
    choices on ``t_f`` and ``x_0``)."""
    ocp = ms.ocp
    lb, ub = np.empty(ms.nz), np.empty(ms.nz)
    lb[ms.ix], ub[ms.ix] = ocp.x_lower, ocp.x_upper
    lb[ms.iu], ub[ms.iu] = ocp.u_lower, ocp.u_upper
    if ms.free_time:
        # t_max sits on the copy T_0 alone (the others get 2 t_max, a safeguard no feasible
        # point reaches): with it on every copy, a solution at t_f = t_max fixes every copy
        # in the active-set polish, the rows T_{k+1} = T_k lose all their free columns,
        # the KKT system is singular and the SQP stalls on unpolished QP steps.  t_min
        # stays on every copy: min-time QP steps push t_f down to it, and a bound on each
        # copy lets ADMM settle them locally instead of along the chain (see the README).
        lo, hi = ocp.tf_bounds
        lb[ms.iT], ub[ms.iT] = lo, 2.0 * hi
        ub[ms.iT[0]] = hi
    # x_0 is fixed by its equality constraint; a box on it as well would make the KKT
    # system singular when x0 sits on a bound, and a noisy measurement just outside a
    # bound infeasible (acados leaves x_0 unbounded for the same reason)
    lb[ms.ix[0]], ub[ms.ix[0]] = -np.inf, np.inf
    lb[ms.i_s], ub[ms.i_s] = 0.0, np.inf
    lb[ms.i_t], ub[ms.i_t] = 0.0, np.inf
    ms.lb, ms.ub = lb, ub


__all__ = ["build_bounds", "build_patterns"]
