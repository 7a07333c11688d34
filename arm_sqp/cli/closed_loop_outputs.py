"""What ``closed-loop`` (and ``demo``, ``sweep``) show of a run: the figures, the offline
Meshcat page and the live viewer, with a task's target, obstacles and floor."""

from __future__ import annotations

import contextlib
import ipaddress
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ..errors import InputError
from .closed_loop_text import EE_PROBLEM, SCENARIO_TEXT, describe_controller, status_text

if TYPE_CHECKING:
    from ..model.arm import Arm
    from ..model.base import ArmModel
    from ..mpc.closed_loop import ClosedLoopResult


PLOT_FILES = ("closed_loop.png", "states_inputs.png", "approach.png", "convergence.png")
"""Figures of ``--plot DIR``: planes against the prediction with the approach and the errors;
states and inputs; the approach to the goal per state; errors and RTI time per sample."""
ESTIMATION_PLOT_FILES = ("estimate.png", "disturbance.png")
"""Figures added with an estimator: the estimate against the true state; with an input
disturbance, the estimated disturbance against the true model error."""


def display_arm(model: ArmModel) -> Arm:
    """The :class:`~arm_sqp.Arm` to draw in Meshcat: ``model`` itself, or for the closed-form
    model the packaged URDF of the same arm."""
    from ..model.arm import Arm

    return model if isinstance(model, Arm) else Arm.from_urdf()


def write_closed_loop_plots(
    res: ClosedLoopResult,
    model: ArmModel,
    directory: str | Path,
    names: tuple[str, ...] = PLOT_FILES,
    artifacts=None,
    geometry=None,
) -> list[Path]:
    """The four figures of :data:`PLOT_FILES` for one run (and, with an estimator, those of
    :data:`ESTIMATION_PLOT_FILES`), written into ``directory`` (each
    on its own through ``artifacts`` when given); ``geometry`` (a
    :class:`~arm_sqp.viz.task_geometry.TaskGeometry`) is drawn on the end-effector panel."""
    from ..viz import plots
    from ..viz import plots_closed_loop as cl

    directory = Path(directory)
    runs = {res.config.scenario: res}
    figures = (
        cl.plot_closed_loop(res, model, geometry=geometry),
        cl.plot_scenarios(runs, model),
        cl.plot_approach(runs, model),
        cl.plot_convergence(runs, f"Closed-loop NMPC (RTI), {res.config.scenario}"),
    )
    pairs = list(zip(figures, names, strict=True))
    pairs += _estimation_figures(res)
    if artifacts is None:
        return [plots.save(fig, directory / n) for fig, n in pairs]
    return [p for fig, n in pairs for p in artifacts.figure("--plot", fig, directory / n)]


def _estimation_figures(res: ClosedLoopResult) -> list:
    """``(figure, name)`` of :data:`ESTIMATION_PLOT_FILES` that the run has data for."""
    from ..viz import plots_estimation as pe

    out = []
    if res.estimates is not None and len(res.estimates):
        out.append((pe.plot_estimate(res), ESTIMATION_PLOT_FILES[0]))
    if res.disturbance_estimates is not None and len(res.disturbance_estimates):
        out.append((pe.plot_disturbance(res), ESTIMATION_PLOT_FILES[1]))
    return out


def closed_loop_html(
    res: ClosedLoopResult, model: ArmModel, path: str | Path, geometry=None
) -> Path:
    """Offline Meshcat page animating the true closed-loop trajectory, end-effector path
    drawn, with the task's target, obstacles and floor (``geometry``) when given."""
    from ..viz import viewer

    arm = display_arm(model)
    traj = res.trajectory()
    cfg = res.config
    title = f"{model.name}: closed-loop NMPC, scenario {cfg.scenario}"
    problem = EE_PROBLEM if geometry is not None and geometry.target is not None else "OCP (16)"
    caption = (
        f"{SCENARIO_TEXT[cfg.scenario]}; {describe_controller(cfg, model, problem)}; "
        f"{status_text(res)}. Green: end-effector path; magenta: end-effector goal"
        f"{_geometry_caption(geometry)}."
    )
    return viewer.write_html(
        arm,
        traj.times,
        traj.X[:, : arm.nq],
        path,
        ee_path=arm.ee_frame,
        title=title,
        caption=caption,
        goal=np.asarray(res.x_goal)[: arm.nq],
        geometry=geometry,
    )


def _geometry_caption(geometry) -> str:
    """What the page's colours mean beyond the path and the goal."""
    if geometry is None:
        return ""
    parts = ["red: obstacles"] if geometry.spheres else []
    if geometry.planes:
        parts.append("brown: floor")
    return "".join(f"; {p}" for p in parts)


def show_meshcat(
    res: ClosedLoopResult,
    model: ArmModel,
    *,
    wait: bool | None = None,
    out: TextIO | None = None,
    host: str = "127.0.0.1",
    geometry=None,
) -> str:
    """Play the closed loop in a live Meshcat viewer; returns its URL.

    Parameters
    ----------
    res : ClosedLoopResult
    model : ArmModel
    wait : bool, optional
        Keep the server until Enter or Ctrl-C.  Default: when stdin is a terminal.  Otherwise
        the server is kept while the animation plays once (``res.times[-1]`` [s]) and then
        ended, so that a script or CI job never hangs.
    out : file, optional
        Where the URL and prompts are printed (default stdout).
    host : str
        Address the viewer's web page listens on (default 127.0.0.1: this machine only).
    geometry : TaskGeometry, optional
        End-effector target, obstacles and floor to show with the motion.
    """
    from ..viz import viewer

    out = sys.stdout if out is None else out
    if wait is None:
        wait = bool(getattr(sys.stdin, "isatty", lambda: False)())
    arm = display_arm(model)
    traj = res.trajectory()
    Q = traj.X[:, : arm.nq]
    with viewer.ArmViewer(arm, host=host) as live:
        url = live.url
        print(f"meshcat viewer at {url}", file=out, flush=True)
        live.show_path(arm.frame_position(Q, arm.ee_frame))
        if geometry is not None:
            live.show_task(geometry)
        live.animate(traj.times, Q)
        if wait:
            with contextlib.suppress(EOFError, KeyboardInterrupt):
                input("press Enter (or Ctrl-C) to close the viewer ")
        else:
            time.sleep(float(res.times[-1] - res.times[0]))
    return url


def check_host(host: str | None, meshcat: bool) -> str:
    """``--host`` as an IP address (default loopback); warns when it opens the page."""
    from ..viz.viewer_server import LOOPBACK

    if host is None:
        return LOOPBACK
    if not meshcat:
        raise InputError("--host is the address of the live viewer: give it with --meshcat")
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        raise InputError(
            f"--host {host!r} is not an IP address (e.g. 127.0.0.1, 0.0.0.0, 192.168.1.5)"
        ) from None
    if not address.is_loopback:
        print(
            f"arm-sqp: warning: the Meshcat page will listen on {address} "
            f"({'every interface' if address.is_unspecified else 'a network address'}): other "
            "machines that reach this one can open it; the scene control port stays on "
            "127.0.0.1",
            file=sys.stderr,
        )
    return str(address)
