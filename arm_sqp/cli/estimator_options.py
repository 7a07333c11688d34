"""``closed-loop``'s estimator options: ``--estimator``, ``--disturbance``, ``--measure``,
``--delay`` and the filter's noise levels, read into
:class:`~arm_sqp.estimation.options.EstimatorOptions` (defaults read from it)."""

from __future__ import annotations

import argparse

from ..errors import InputError
from ..estimation.options import (
    D_STD_DEFAULTS,
    DELAY_MEASURED,
    DISTURBANCES,
    ESTIMATORS,
    MEASUREMENTS,
    EstimatorOptions,
)
from . import args as cli_args
from .solve_options import number


def _delay(text: str):
    if text == DELAY_MEASURED:
        return text
    return number(text)


def add_estimator_options(parser: argparse.ArgumentParser) -> None:
    """The ``estimator`` option group of ``closed-loop``."""
    d = EstimatorOptions()
    g = parser.add_argument_group(
        "estimator",
        "state estimation and offset-free control (docs/estimation.md); the defaults are the "
        "report's loop: the measured state goes to the controller",
    )
    g.add_argument(
        "--estimator", choices=ESTIMATORS, default=d.kind,
        help="none: the measurement is the state; ekf: extended Kalman filter on the "
        f"controller's model (default {d.kind})",
    )  # fmt: skip
    g.add_argument(
        "--disturbance", choices=DISTURBANCES, default=d.disturbance,
        help="input: estimate a constant torque offset per joint and use it in the OCP "
        f"(offset-free MPC; needs --estimator ekf; default {d.disturbance})",
    )  # fmt: skip
    g.add_argument(
        "--measure", metavar="WHAT", default=d.measure,
        help=f"what the sensor gives: {', '.join(MEASUREMENTS)} or state components such as "
        f"q1,q2 (1-based); anything but state needs --estimator ekf (default {d.measure})",
    )  # fmt: skip
    g.add_argument(
        "--delay", type=_delay, metavar="S|measured",
        help="computation delay [s]: the input arrives that long after the measurement (the "
        "previous one is held meanwhile) and the controller predicts the state over it; "
        f"'{DELAY_MEASURED}': the measured feedback time (default {d.delay:g}: none)",
    )  # fmt: skip
    cli_args.add_vector_argument(
        g, "--process-std", metavar="Q,DQ,D",
        help="the filter's process noise per sample: positions [rad], velocities [rad/s], "
        "disturbance random walk [fraction of the effort limit] (default "
        f"{d.q_std:g},{d.dq_std:g},{D_STD_DEFAULTS[0]:g}; the last {D_STD_DEFAULTS[1]:g} "
        "when velocities are not measured)",
    )  # fmt: skip
    g.add_argument(
        "--measurement-std", type=number, metavar="S",
        help="the filter's measurement noise standard deviation (default: --noise-std, "
        "also without noise)",
    )  # fmt: skip
    cli_args.add_vector_argument(
        g, "--initial-std", metavar="X,D",
        help="the filter's initial uncertainty: state [rad, rad/s] around x0, disturbance "
        f"[fraction of the effort limit] (default {d.x0_std:g},{d.d0_std:g})",
    )  # fmt: skip


def estimator_of(args: argparse.Namespace) -> EstimatorOptions:
    """The :class:`EstimatorOptions` of the options (an ``InputError`` names a bad one)."""
    kw: dict = {"kind": args.estimator, "disturbance": args.disturbance, "measure": args.measure}
    if args.delay is not None:
        kw["delay"] = args.delay
    for option, value, keys in (
        ("--process-std", args.process_std, ("q_std", "dq_std", "d_std")),
        ("--initial-std", args.initial_std, ("x0_std", "d0_std")),
    ):
        if value is None:
            continue
        if len(value) != len(keys):
            raise InputError(f"{option} takes {len(keys)} numbers, got {len(value)}")
        kw.update(zip(keys, (float(v) for v in value), strict=True))
    if args.measurement_std is not None:
        kw["r_std"] = args.measurement_std
    filter_options = ("--process-std", "--measurement-std", "--initial-std")
    given = [o for o in filter_options if getattr(args, o[2:].replace("-", "_")) is not None]
    if given and args.estimator == "none":
        raise InputError(f"{', '.join(given)} set the filter of --estimator ekf; none is chosen")
    return EstimatorOptions(**kw)
