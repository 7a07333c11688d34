"""``closed-loop``'s plant options: ``--plant own|mujoco``, MuJoCo's step and integrator, and
the plant-only disturbances (``--payload``, ``--viscous-friction``, ``--coulomb-friction``),
read into :class:`~arm_sqp.mpc.plant_options.PlantOptions`."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from ..errors import InputError
from ..mpc.plant_options import (
    MUJOCO_DEFAULT_TIMESTEP,
    MUJOCO_INTEGRATORS,
    PLANT_KINDS,
    PlantOptions,
)
from . import args as cli_args
from .solve_options import number

if TYPE_CHECKING:
    from ..model.base import ArmModel
    from ..mpc.config import ClosedLoopConfig

MUJOCO_ONLY = ("--plant-timestep", "--plant-integrator")


def add_plant_options(parser: argparse.ArgumentParser) -> None:
    """The ``plant`` option group."""
    d = PlantOptions()
    g = parser.add_argument_group("plant (the simulated true arm; the controller never sees it)")
    g.add_argument(
        "--plant", choices=PLANT_KINDS, default=d.kind,
        help="own: arm_sqp's RK4 of the Pinocchio model; mujoco: MuJoCo on the same URDF "
        f"(pip install 'arm-sqp[sim]'); default {d.kind}",
    )  # fmt: skip
    g.add_argument(
        "--plant-timestep", type=number, metavar="S",
        help=f"MuJoCo's step [s] (default {MUJOCO_DEFAULT_TIMESTEP:g}: MuJoCo's own); "
        "ceil(dt / S) equal steps per controller interval",
    )  # fmt: skip
    g.add_argument(
        "--plant-integrator", choices=MUJOCO_INTEGRATORS,
        help=f"MuJoCo's integrator (default {d.integrator}, MuJoCo's own)",
    )  # fmt: skip
    g.add_argument(
        "--payload", type=number, metavar="KG",
        help="a point mass [kg] on the end-effector frame of the plant only (default none)",
    )  # fmt: skip
    cli_args.add_vector_argument(
        g, "--payload-offset", metavar="X,Y,Z",
        help="where the payload sits in the end-effector frame [m] (default 0,0,0)",
    )  # fmt: skip
    cli_args.add_vector_argument(
        g, "--viscous-friction", metavar="D",
        help="joint viscous friction of the plant [Nm s/rad], one value or one per joint "
        "(default 0)",
    )  # fmt: skip
    cli_args.add_vector_argument(
        g, "--coulomb-friction", metavar="F",
        help="joint Coulomb friction of the plant [Nm], exact with stiction, one value or "
        "one per joint (default 0)",
    )  # fmt: skip
    g.add_argument(
        "--urdf-dynamics", choices=("yes", "no"),
        help="add the URDF's <dynamics damping friction> to the plant's friction (default: "
        "yes with --plant mujoco, whose parser reads them; no with the own plant, whose "
        "Pinocchio model ignores them as the controller's does)",
    )  # fmt: skip


def plant_of(args: argparse.Namespace) -> PlantOptions:
    """The :class:`PlantOptions` the options describe; options of the other plant refused."""
    if args.plant != "mujoco":
        given = [o for o in MUJOCO_ONLY if getattr(args, o[2:].replace("-", "_")) is not None]
        if given:
            raise InputError(f"{given[0]} sets MuJoCo's integration: use it with --plant mujoco")
    if args.payload_offset is not None and args.payload is None:
        raise InputError("--payload-offset places a payload: give its mass with --payload KG")
    kw: dict = {"kind": args.plant}
    for key, value in (
        ("timestep", args.plant_timestep),
        ("integrator", args.plant_integrator),
        ("payload_mass", args.payload),
        ("payload_offset", args.payload_offset),
    ):
        if value is not None:
            kw[key] = value
    if args.urdf_dynamics is not None:
        kw["urdf_dynamics"] = args.urdf_dynamics == "yes"
    for key in ("viscous_friction", "coulomb_friction"):
        value = getattr(args, key)
        if value is not None:
            kw[key] = float(value[0]) if value.size == 1 else tuple(value)
    return PlantOptions(**kw)


def check_plant(config: ClosedLoopConfig, model: ArmModel) -> None:
    """Build the plant of ``config`` once, so that a plant the arm cannot have (MuJoCo not
    installed, a payload on the closed form, a friction vector of the wrong size) stops the
    command before any solve."""
    import numpy as np

    from ..mpc.plant_options import make_plant

    make_plant(config, model, np.asarray(config.x0, float))
