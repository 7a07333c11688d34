"""Central finite differences, the reference every derivative test compares with."""

from __future__ import annotations

import numpy as np


def central_difference(fun, x, eps: float = 1e-6, relative: bool = False) -> np.ndarray:
    """Jacobian of ``fun`` at ``x`` (1-D), one column per entry of ``x``.

    ``relative``: step ``eps * max(1, |x_j|)`` per entry instead of ``eps``.
    """
    x = np.atleast_1d(np.asarray(x, dtype=float))
    cols = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = eps * max(1.0, abs(x[i])) if relative else eps
        cols.append((fun(x + dx) - fun(x - dx)) / (2 * dx[i]))
    return np.stack(cols, axis=-1)
