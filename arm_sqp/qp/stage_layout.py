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
    state size for free time, where ``T_0`` has no initial row).
    """

    N: int
    nx: int
    nu: int
    n_terminal: int = 0
    n_initial: int | None = None

    @property
    def n0(self) -> int:
        """Rows of the initial condition."""
        return self.nx if self.n_initial is None else self.n_initial


def stage_layout(ms) -> tuple[StageLayout | None, str]:
    """The layout of a :class:`~arm_sqp.ocp.transcription.MultipleShooting` and ``""`` (every
    transcription of the package has one, fixed or free final time; the pair keeps the
    ``(None, why)`` form for callers that pass a QP without one), or ``(None, why)`` when
    the transcription has path constraints (their slack block follows the last node)."""
    if getattr(ms, "ng", 0) or getattr(ms, "nt", 0):
        return None, (
            f"path or terminal inequalities ({ms.ng} rows per node, {ms.nt} at the last node; "
            "slacks after the last node): the stage-wise path does not take them"
        )
    n_term = ms.nx if ms.ocp.terminal_constraint else 0
    if ms.free_time:  # node (x_k, T_k): T_{k+1} = T_k is a dynamics row, T_0 has no x0 row
        return StageLayout(ms.N, ms.na, ms.nu, n_term, ms.nx), ""
    return StageLayout(ms.N, ms.nx, ms.nu, n_term), ""


def _maps(P_upper: sp.csc_matrix, A: sp.csc_matrix, lay: StageLayout):
    """Index maps from the CSC data of P and A to the stage blocks, or a reason string."""
    N, nx, nu, nt, n0 = lay.N, lay.nx, lay.nu, lay.n_terminal, lay.n0
    nb = nx + nu
    nz, m = N * nb + nx, n0 + N * nx + nt
    if P_upper.shape != (nz, nz) or A.shape != (m, nz):
        return f"shapes {P_upper.shape}, {A.shape} do not match the layout {lay}"
    Pc = P_upper.tocoo()  # CSC order is kept by tocoo
    r, c = Pc.row, Pc.col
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
    term = r >= n0 + N * nx
    const[term] = c[term] == (N * nb + r - n0 - N * nx)[term]
    if np.any((amap < 0) & ~const):
        return "A has entries outside the multiple-shooting pattern"
    mapped = amap[amap >= 0]
    if len(np.unique(mapped)) != len(mapped):
        return "A has repeated entries in a stage block"
    if n0 == nx and len(mapped) != N * nx * nb:
        return "A does not carry dense A_k, B_k blocks"  # (the RTI preparation writes them)
    return p1.astype(_I32), p2.astype(_I32), amap.astype(_I32), np.flatnonzero(const)
