"""Whether a measurement model lets the filter see the state and the disturbance: the
Hautus (PBH) test of the augmented model linearised at the goal.

The filter on ``xi = [x, d]`` with ``A = [[A_x, B_d], [0, I]]`` and ``C = [C_x, 0]`` can only
converge if ``(A, C)`` is detectable: ``rank [lambda I - A; C] = n`` for every eigenvalue
``|lambda| >= 1``.  At ``lambda = 1`` (the disturbance's own eigenvalue) this is the rank
condition of Pannocchia and Rawlings (2003), ``rank [[A_x - I, B_d], [C_x, 0]] = nx + nd``,
which needs at least as many measured components as disturbances (``nd <= ny``, Maeder,
Borrelli and Morari 2009).  See ``docs/estimation.md`` for why positions alone satisfy it.

Numerics: each column of ``[lambda I - A; C]`` is scaled to unit length (the state's and the
disturbance's units differ by orders of magnitude) and the matrix counts as rank deficient when
its smallest singular value is below :data:`RANK_TOL`; eigenvalues within
:data:`UNIT_TOL` of 1 are tested at exactly 1 (a double integrator, a joint without gravity
stiffness, has a defective eigenvalue there that ``eig`` scatters by ``sqrt(eps)``).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

RANK_TOL = 1e-9
"""Smallest singular value of the column-scaled PBH matrix below which it is rank deficient."""
UNIT_TOL = 1e-6
"""Eigenvalues with ``|lambda| >= 1 - UNIT_TOL`` are tested; within it of 1, at 1."""


def undetectable_modes(A: np.ndarray, C: np.ndarray) -> list[tuple[complex, np.ndarray]]:
    """``(lambda, v)`` for every eigenvalue ``|lambda| >= 1`` of ``A`` where ``[lambda I - A;
    C]`` loses rank, with ``v`` its null vector (unit length; the unmeasured direction).  The
    eigenvalue 1 is always tested."""
    n = A.shape[0]
    lams = [1.0 + 0.0j]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1.0 - UNIT_TOL and abs(lam - 1.0) > UNIT_TOL and lam.imag >= 0.0:
            lams.append(complex(lam))
    out = []
    for lam in lams:
        Mx = np.vstack([lam * np.eye(n) - A, C.astype(complex)])
        norms = np.linalg.norm(Mx, axis=0)
        norms[norms == 0] = 1.0
        _, s, vh = np.linalg.svd(Mx / norms)
        if s[-1] < RANK_TOL:
            v = vh[-1].conj() / norms
            out.append((lam, v / np.linalg.norm(v)))
    return out


def check_detectable(A: np.ndarray, C: np.ndarray, nx: int, names: tuple[str, ...], measure: str):
    """Raise an :class:`InputError` when ``(A, C)`` is not detectable (see the module
    docstring); ``names`` are the state's components, ``measure`` the measurement's option."""
    n = A.shape[0]
    nd, ny = n - nx, C.shape[0]
    if nd > ny:
        raise InputError(
            f"the input disturbance ({nd} torque offsets) is not detectable from --measure "
            f"{measure}: {ny} measured components, at least {nd} are needed (n_d <= n_y); "
            "measure the positions (--measure position or state)"
        )
    bad = undetectable_modes(A, C)
    if not bad:
        return
    lam, v = bad[0]
    labels = [*names, *(f"d{i + 1}" for i in range(nd))]
    big = np.abs(v) > 0.1 * np.abs(v).max()
    hidden = ", ".join(lab for lab, b in zip(labels, big, strict=True) if b)
    what = "the input disturbance" if nd and np.any(big[nx:]) else "the state"
    raise InputError(
        f"{what} is not detectable from --measure {measure}: at the goal the mode of "
        f"eigenvalue {lam.real:.6g}{'' if abs(lam.imag) < 1e-12 else f'{lam.imag:+.3g}j'} "
        f"(along {hidden}) does not show in the measurement; measure the positions "
        "(--measure position or state)"
    )
