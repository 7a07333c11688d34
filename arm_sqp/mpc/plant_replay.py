"""The inputs of a closed loop replayed through another plant (own against MuJoCo): the path
they give open loop, and the difference each controller interval makes on its own.

Open loop, two plants drift apart wherever the arm is unstable (the report's arm ends upright:
a small difference grows without feedback), so :func:`interval_differences` also restarts the
other plant from every recorded state for one interval: the difference that one interval of the
other plant's physics and integrator makes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..model.base import ArmModel
from .config import ClosedLoopConfig
from .plant_options import PlantOptions, make_plant
from .result import ClosedLoopResult


@dataclass(frozen=True)
class Replay:
    """A closed loop's inputs through another plant.

    Attributes
    ----------
    times : array (K m + 1,)
        Controller-interval times [s].
    X_recorded, X_replayed : arrays (K m + 1, nx)
        The loop's true path and the other plant's, open loop from the same start.
    interval_difference : array (K m,)
        ``||F_other(x_k, u_k) - x_{k+1}||`` with ``x_k`` the recorded states: one interval of
        the other plant from where the loop's plant was.
    plant : PlantOptions
        The other plant.
    """

    times: np.ndarray
    X_recorded: np.ndarray
    X_replayed: np.ndarray
    interval_difference: np.ndarray
    plant: PlantOptions

    @property
    def open_loop_difference(self) -> np.ndarray:
        """``||x_replayed - x_recorded||`` per interval time."""
        return np.linalg.norm(self.X_replayed - self.X_recorded, axis=1)


def replay(result: ClosedLoopResult, model: ArmModel, plant: PlantOptions) -> Replay:
    """The inputs ``result.U`` of a closed loop on ``model`` applied to ``plant`` (with the
    loop's interval ``h`` and, for the own plant, its substeps and method; no noise)."""
    cfg: ClosedLoopConfig = replace(result.config, plant=plant)
    X, U = result.X_path, result.U
    other = make_plant(cfg, model, X[0])
    replayed = np.empty_like(X)
    replayed[0] = X[0]
    for k, u in enumerate(U):
        replayed[k + 1] = other.step(u)
    jump = np.empty(len(U))
    for k, u in enumerate(U):
        other.x0 = X[k]
        other.reset()
        jump[k] = np.linalg.norm(other.step(u) - X[k + 1])
    times = np.arange(len(X)) * cfg.h
    return Replay(times, X, replayed, jump, plant)
