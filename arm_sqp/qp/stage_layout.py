"""The block structure of the multiple-shooting QP (:class:`StageLayout`) and the index maps
from its sparse patterns to the stage blocks that the compiled Riccati of
:mod:`arm_sqp.qp.riccati` reads (see that module for the QP's form).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

_I32 = np.int32


@dataclass(frozen=True)
class StageLayout:
    """Block structure of a multiple-shooting QP (fixed or free final time).

    Attributes
    ----------
    N : int, intervals;  nx, nu : int, node and input sizes (a node of a free-time problem
    is ``(x_k, T_k)``);  n_terminal : int, rows of the terminal constraint ``x_N = x_goal``
    on the first components of the last node (0 or the state size);  n_initial : int or
    None, rows of ``x_0 = x0`` on the first components of node 0 (``None``: all ``nx``; the
    state size for free time, where ``T_0`` has no initial row);  ng : int, path rows
    ``g_r' x_k + s_r = b_r`` per node ``k = 1..N`` (fixed time only), their slacks ``s``
    after ``x_N`` and their rows after the terminal ones, as the transcription orders them.
    """

    N: int
    nx: int
    nu: int
    n_terminal: int = 0
    n_initial: int | None = None
    ng: int = 0

    @property
    def n0(self) -> int:
        """Rows of the initial condition."""
        return self.nx if self.n_initial is None else self.n_initial

    @property
    def nz(self) -> int:
        """Variables: the stages, the last node and the slacks."""
        return self.N * (self.nx + self.nu) + self.nx + self.N * self.ng

    @property
    def m(self) -> int:
        """Equality rows: initial, continuity, terminal, path."""
        return self.n0 + self.N * self.nx + self.n_terminal + self.N * self.ng


def stage_layout(ms) -> tuple[StageLayout | None, str]:
    """The layout of a :class:`~arm_sqp.ocp.transcription.MultipleShooting` and ``""`` (fixed
    final time with or without path constraints, free final time without; the pair keeps
    the ``(None, why)`` form for callers that pass a QP without one), or ``(None, why)``
    for free final time with path constraints and for terminal inequalities."""
    ng = int(getattr(ms, "ng", 0))
    if getattr(ms, "nt", 0):
        return None, (
            f"terminal inequalities ({ms.nt} rows at the last node, slacks last): the "
            "stage-wise path does not take them"
        )
    n_term = ms.nx if ms.ocp.terminal_constraint else 0
    if ms.free_time:  # node (x_k, T_k): T_{k+1} = T_k is a dynamics row, T_0 has no x0 row
        if ng:
            return None, (
                f"path constraints ({ng} rows per node) on a free-time problem: the "
                "stage-wise path takes them at fixed final time only"
            )
        return StageLayout(ms.N, ms.na, ms.nu, n_term, ms.nx), ""
    return StageLayout(ms.N, ms.nx, ms.nu, n_term, ng=ng), ""


def _maps(P_upper: sp.csc_matrix, A: sp.csc_matrix, lay: StageLayout):
    """Index maps from the CSC data of P and A to the stage blocks (``pmap1, pmap2, amap``,
    the constant entries of A, and amap's inverses ``apos, gpos``), or a reason string."""
    N, nx, nu, nt, n0, ng = lay.N, lay.nx, lay.nu, lay.n_terminal, lay.n0, lay.ng
    nb = nx + nu
    nz, m = lay.nz, lay.m
    if P_upper.shape != (nz, nz) or A.shape != (m, nz):
        return f"shapes {P_upper.shape}, {A.shape} do not match the layout {lay}"
    if ng and lay.n0 != nx:
        return "path rows need a fixed-time layout"
    Pc = P_upper.tocoo()  # CSC order is kept by tocoo
    r, c = Pc.row, Pc.col
    if np.any(c >= N * nb + nx):
        return "P has entries on the slacks of the path rows"
    kr, kc = np.minimum(r // nb, N), np.minimum(c // nb, N)
    if np.any(kr != kc) or np.any(r > c):
        return "P is not block diagonal over the stages (or not upper triangular)"
    i, j = r - kr * nb, c - kc * nb
    final = kr == N
    p1 = np.where(final, N * nb * nb + i * nx + j, kr * nb * nb + i * nb + j)
    p2 = np.where(final, N * nb * nb + j * nx + i, kr * nb * nb + j * nb + i)
    p2 = np.where(i == j, -1, p2)
    Ac = A.tocoo()
    r, c = Ac.row, Ac.col
    amap = np.full(len(r), -1)
    const = np.zeros(len(r), dtype=bool)
    init = r < n0
    const[init] = c[init] == r[init]
    cont = (r >= n0) & (r < n0 + N * nx)
    k, ii = (r - n0) // nx, (r - n0) % nx
    own = cont & (c >= k * nb) & (c < (k + 1) * nb)
    amap[own] = (k * nx * nb + ii * nb + c - k * nb)[own]
    const[cont] = c[cont] == ((k + 1) * nb + ii)[cont]
    term = (r >= n0 + N * nx) & (r < n0 + N * nx + nt)
    const[term] = c[term] == (N * nb + r - n0 - N * nx)[term]
    # path row rr of node k = rr // ng + 1: g_rr' on x_k (into G after the A_k, B_k blocks),
    # +1 on its slack
    path = r >= n0 + N * nx + nt
    rr = r - (n0 + N * nx + nt)
    kk = rr // max(ng, 1) + 1
    on_x = path & (c >= kk * nb) & (c < kk * nb + nx)
    amap[on_x] = (N * nx * nb + rr * nx + c - kk * nb)[on_x]
    const[path] = c[path] == (N * nb + nx + rr)[path]
    if np.any((amap < 0) & ~const):
        return "A has entries outside the multiple-shooting pattern"
    mapped = amap[amap >= 0]
    if len(np.unique(mapped)) != len(mapped):
        return "A has repeated entries in a stage block"
    if np.any(np.bincount(c[path & const], minlength=nz)[N * nb + nx :] != 1):
        return "a path row without its slack (or a slack in two rows)"
    if n0 == nx and np.count_nonzero(mapped < N * nx * nb) != N * nx * nb:
        return "A does not carry dense A_k, B_k blocks"  # (the RTI preparation writes them)
    # the inverse of amap: the position in A's values of each entry of [A_k, B_k] and of G
    # (-1: not in the pattern), so that the kernel scatters sequentially
    n_ab, n_g = N * nx * nb, N * ng * nx
    apos, gpos = np.full(max(n_ab, 1), -1, _I32), np.full(max(n_g, 1), -1, _I32)
    on_ab, on_g = (amap >= 0) & (amap < n_ab), amap >= n_ab
    apos[amap[on_ab]], gpos[amap[on_g] - n_ab] = np.flatnonzero(on_ab), np.flatnonzero(on_g)
    maps = p1.astype(_I32), p2.astype(_I32), amap.astype(_I32), np.flatnonzero(const)
    return (*maps, apos, gpos)
