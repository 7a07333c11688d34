"""Trajectories of a solve or a closed-loop run (:mod:`.series`) and their files, ``.npz``,
``.csv`` or ``.json`` (:mod:`.files`: :func:`save`, :func:`load`)."""

from .files import SAVE_FORMATS, check_save_path, load, save
from .series import (
    Series,
    Trajectories,
    from_closed_loop,
    from_solve,
    input_series,
    joint_units,
    state_series,
)

__all__ = [
    "SAVE_FORMATS",
    "Series",
    "Trajectories",
    "check_save_path",
    "from_closed_loop",
    "from_solve",
    "input_series",
    "joint_units",
    "load",
    "save",
    "state_series",
]
