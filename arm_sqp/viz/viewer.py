"""Meshcat display of an arm: live viewer, animations and self-contained HTML pages.

All Meshcat code of arm_sqp lives in this module and in :mod:`arm_sqp.viz.viewer_server` (the
server child process).  It wraps :class:`pinocchio.visualize.MeshcatVisualizer` (meshcat
0.3.2) and works around three details of that version: its server's web page listens on every
interface and outlives a killed parent, so the server is started by
:mod:`arm_sqp.viz.viewer_server` (loopback by default, ends with its parent);
``Visualizer.close()`` is broken, so the server subprocess is ended through
``vis.window.server_proc``; and the camera is set through the ``/Cameras/default`` nodes,
because ``Visualizer`` has no camera helpers.

World coordinates are Pinocchio's: metres, z up.  The packaged two-link arm moves in the
world x-z plane, which the default camera looks at from -y (x to the right, z up).
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation
from numpy.typing import ArrayLike
from pinocchio.visualize import MeshcatVisualizer

from ..errors import InputError
from . import viewer_page, viewer_server
from .task_geometry import TaskGeometry
from .viewer_task import draw_obstacles
from .viewer_window import connect, window_on
from .visuals import reach_of, visual_models

__all__ = ["ArmViewer", "visual_models", "write_html"]

#: Direction from the camera target to the camera (world frame): mostly from -y, slightly
#: from the right and from above, so that a planar x-z arm is seen face on with some depth.
CAMERA_DIRECTION = np.array([0.15, -1.0, 0.25])
EE_PATH_COLOR = 0x22AA44
GOAL_COLOR = 0xCC33CC
"""Magenta goal marker (a hue far from the links' orange and blue and the path's green)."""


class ArmViewer:
    """A Meshcat scene showing one arm, backed by a meshcat server.

    Parameters
    ----------
    arm : arm_sqp.Arm
        The arm to show (its visual geometry is read from ``arm.urdf_path``).
    zmq_url : str, optional
        ZeroMQ address of a running ``meshcat-server`` (e.g. ``"tcp://127.0.0.1:6000"``).
        When None, a new server subprocess is started and :meth:`close` ends it.
    host : str
        Address the web page of a new server listens on: ``"127.0.0.1"`` (default, this
        machine only); ``"0.0.0.0"`` or a LAN address opens it to other machines.
    open : bool
        Open the page in the default web browser.
    camera_position, camera_target : array_like, shape (3,), optional
        Camera placement in the world frame [m]; by default the camera looks at the base from
        -y (slightly from the right and above) at 1.85 times the arm's reach.

    Notes
    -----
    The web page of a server started here listens on ``host`` only, its ZeroMQ port on
    127.0.0.1, and the server ends when this process does, however it ends
    (:mod:`arm_sqp.viz.viewer_server`).  Use as a context manager, or call :meth:`close`, to end
    it as soon as it is no longer needed.
    """

    def __init__(
        self,
        arm: Any,
        zmq_url: str | None = None,
        open: bool = False,
        *,
        host: str = viewer_server.LOOPBACK,
        camera_position: ArrayLike | None = None,
        camera_target: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        self.arm = arm
        visual = visual_models(arm)
        if zmq_url is None:
            proc, zmq_url, web_url = viewer_server.start(host)
            try:
                window = window_on(zmq_url, web_url, proc)
            except BaseException:
                viewer_server.stop(proc)
                raise
        else:
            window = connect(zmq_url)
        self.vis = meshcat.Visualizer(window=window)
        self.camera_target = np.zeros(3)
        self._closed = False
        try:
            self.viz = MeshcatVisualizer(arm.model, None, visual)
            self.viz.initViewer(viewer=self.vis, open=open)
            self.viz.loadViewerModel(rootNodeName="arm")
            self.viz.setBackgroundColor("gray")  # neutral, unlike meshcat's blue default
            self.vis["/Axes"].set_property("visible", False)  # its blue z axis looks like link 2
            if camera_position is None:
                reach = max(reach_of(arm.model), 0.3)
                camera_position = np.asarray(camera_target, float) + 1.85 * reach * (
                    CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
                )
            self.set_camera(camera_position, camera_target)
            self.display(pin.neutral(arm.model))
        except BaseException:
            self.close()
            raise

    @property
    def url(self) -> str:
        """Address of the live page, e.g. ``http://127.0.0.1:7000/static/``."""
        return self.vis.url()

    @property
    def server_proc(self) -> subprocess.Popen | None:
        """The meshcat server subprocess this viewer started (None when it connected)."""
        return self.vis.window.server_proc

    def set_camera(self, position: ArrayLike, target: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Place the camera at ``position`` looking at ``target`` (world frame, [m])."""
        position = np.asarray(position, dtype=float)
        target = np.asarray(target, dtype=float)
        if (
            position.shape != (3,)
            or target.shape != (3,)
            or not (np.all(np.isfinite(position)) and np.all(np.isfinite(target)))
        ):
            raise InputError(
                f"camera position and target must be finite 3-vectors, got {position} and {target}"
            )
        # The camera sits in /Cameras/default/rotated, which turns three.js' y-up axes into
        # z-up: world (x, y, z) = (x, -z, y).  Its orbit controls look at the three.js world
        # point controls.target, (0, 0, 0) unless set: meshcat 0.3.2 has no command for it,
        # so the target reaches offline pages through a script (static_html) and the live
        # page orbits the world origin.
        self.vis["/Cameras/default"].set_transform(np.eye(4))
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(position[0]), float(position[2]), float(-position[1])]
        )
        self.camera_target = target

    def display(self, q: ArrayLike) -> None:
        """Show the arm at joint positions ``q``, shape (nq,) [rad] (or [m])."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.arm.model.nq,) or not np.all(np.isfinite(q)):
            raise InputError(
                f"q must be a finite array of shape ({self.arm.model.nq},), got shape "
                f"{q.shape}: {q}"
            )
        self.viz.display(q)

    def animate(self, times: ArrayLike, Q: ArrayLike, *, repeat: int = 1) -> None:
        """Play a joint trajectory as a Meshcat animation, one key frame per sample.

        Parameters
        ----------
        times : array_like, shape (n_samples,)
            Sample times [s], finite and strictly increasing; samples may be unevenly spaced.
        Q : array_like, shape (n_samples, nq)
            Joint positions [rad] (or [m]) at those times.
        repeat : int
            Number of times the animation is played (it then stays at the last sample).
        """
        times, Q = _check_trajectory(self.arm, times, Q)
        if int(repeat) < 1:
            raise InputError(f"repeat must be a positive integer, got {repeat}")
        # Key frames sit at (t - t0) * fps, so that they play at the sample times.
        fps = (len(times) - 1) / (times[-1] - times[0])
        animation = Animation(default_framerate=fps)
        self.display(Q[0])
        viewer = self.viz.viewer
        try:
            for t, q in zip(times, Q, strict=True):
                with animation.at_frame(viewer, (t - times[0]) * fps) as frame:
                    self.viz.viewer = frame  # pinocchio writes the placements into the frame
                    self.viz.display(q)
        finally:
            self.viz.viewer = viewer
        self.vis.set_animation(animation, play=True, repetitions=int(repeat))

    def show_path(
        self, points: ArrayLike, *, name: str = "ee_path", color: int = EE_PATH_COLOR
    ) -> None:
        """Draw a polyline, e.g. the end-effector path of a closed-loop run.

        Parameters
        ----------
        points : array_like, shape (n_points, 3)
            Vertices in the world frame [m] (e.g. ``arm.frame_position(Q, arm.ee_frame)``).
        name : str
            Scene node; drawing again under the same name replaces the line.
        color : int
            Colour as 0xRRGGBB.
        """
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
            raise InputError(f"points must have shape (n_points >= 2, 3), got {points.shape}")
        if not np.all(np.isfinite(points)):
            raise InputError("points must be finite")
        self.vis[name].set_object(
            mg.Line(
                mg.PointsGeometry(points.T.astype(np.float32)),
                mg.LineBasicMaterial(color=color, linewidth=2.0),
            )
        )

    def show_goal(self, point: ArrayLike, *, radius: float = 0.06, name: str = "goal") -> None:
        """Mark a goal position ``point`` (3,) [m] with a translucent magenta sphere of
        ``radius`` [m]."""
        point = np.asarray(point, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise InputError(f"goal point must be a finite 3-vector, got {point}")
        self.vis[name].set_object(
            mg.Sphere(float(radius)),
            mg.MeshLambertMaterial(color=GOAL_COLOR, opacity=0.85, transparent=True),
        )
        self.vis[name].set_transform(meshcat.transformations.translation_matrix(point))

    def show_task(self, geometry: TaskGeometry) -> None:
        """Draw a task's geometry: the end-effector target as a magenta sphere
        (:meth:`show_goal`), each keep-out sphere as a translucent red sphere of its radius,
        each half-space as a translucent brown slab on its boundary (on the forbidden side,
        spanning three times the arm's reach)."""
        reach = max(reach_of(self.arm.model), 0.3)
        if geometry.target is not None:
            self.show_goal(geometry.target, radius=0.045 * reach, name="target")
        draw_obstacles(self.vis, geometry, reach)

    def frame_motion(
        self, Q: ArrayLike, extra_points: ArrayLike | None = None, floor: float | None = None
    ) -> float:
        """Fit the camera to every pose of ``Q`` (n, nq) and put the floor under them.

        The camera looks from :data:`CAMERA_DIRECTION` at the centre of the bounding box of
        the motion and of ``extra_points`` (m, 3) [m] (e.g. :meth:`TaskGeometry.points`)
        (:func:`arm_sqp.viz.viewer_page.camera_for`); the grid moves down to just below the
        lowest point reached, or to ``floor`` [m] (a task's floor) when that is lower, and a
        grey pedestal carries the base down to it.  Returns the floor height [m].
        """
        Q = _check_Q(self.arm, Q)
        points = viewer_page.motion_points(self.arm, Q)
        if extra_points is not None and len(extra_points):
            points = np.vstack([points, np.asarray(extra_points, dtype=float).reshape(-1, 3)])
        reach = max(reach_of(self.arm.model), 0.3)
        position, target = viewer_page.camera_for(points, CAMERA_DIRECTION, 0.5 * reach)
        self.set_camera(position, target)
        lowest = viewer_page.floor_height(points, 0.0)
        floor = lowest if floor is None else min(lowest, float(floor))
        self.vis["/Grid"].set_transform(meshcat.transformations.translation_matrix([0, 0, floor]))
        if floor < 0.0:
            width = 0.08 * reach
            self.vis["pedestal"].set_object(
                mg.Box([width, width, -floor]), mg.MeshLambertMaterial(color=0x777777)
            )
            self.vis["pedestal"].set_transform(
                meshcat.transformations.translation_matrix([0, 0, 0.5 * floor])
            )
        return floor

    def static_html(self) -> str:
        """Self-contained HTML page (about 1 MB) of the current scene and animation.

        The page embeds meshcat's viewer script, so it opens offline; the camera looks at
        the target of :meth:`set_camera`.
        """
        return viewer_page.add_camera_target(self.vis.static_html(), self.camera_target)

    def close(self) -> None:
        """Close the connection and end the server subprocess, if this viewer started one."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        window = self.vis.window
        window.zmq_socket.close(linger=0)
        viewer_server.stop(window.server_proc)

    def __enter__(self) -> ArmViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_html(
    arm: Any,
    times: ArrayLike,
    Q: ArrayLike,
    path: str | Path,
    *,
    ee_path: ArrayLike | str | None = None,
    repeat: int = 1,
    title: str | None = None,
    caption: str = "",
    goal: ArrayLike | None = None,
    geometry: TaskGeometry | None = None,
) -> Path:
    """Write a self-contained HTML page animating a joint trajectory.

    A temporary meshcat server is started and ended before returning.  The camera frames the
    whole motion and the floor lies under it (:meth:`ArmViewer.frame_motion`); with a
    ``title`` the page shows it, the ``caption`` and a time readout at the top left.

    Parameters
    ----------
    arm : arm_sqp.Arm
        The arm.
    times : array_like, shape (n_samples,)
        Sample times [s], finite and strictly increasing.
    Q : array_like, shape (n_samples, nq)
        Joint positions [rad] (or [m]).
    path : str or pathlib.Path
        Output file; parent directories are created.
    ee_path : array_like of shape (n_points, 3), str, or None
        Polyline to draw [m], or the name of a frame of ``arm.model`` whose path along ``Q``
        is drawn (e.g. ``"ee"``).
    repeat : int
        Number of times the animation plays when the page opens.
    title, caption : str, optional
        Text shown over the scene (e.g. arm, problem and scenario); the title also names the
        page.
    goal : array_like, shape (nq,), optional
        Goal joint positions [rad or m]: the end-effector frame's position there is marked
        with a magenta sphere.
    geometry : TaskGeometry, optional
        End-effector target, keep-out spheres and half-spaces (floor) to draw
        (:meth:`ArmViewer.show_task`); the camera frames them with the motion.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    times, Q = _check_trajectory(arm, times, Q)
    if isinstance(ee_path, str):
        ee_path = arm.frame_position(Q, ee_path)
    goal_point = None
    if goal is not None:
        goal_q = np.asarray(goal, dtype=float).reshape(1, -1)
        goal_point = arm.frame_position(goal_q[0], arm.ee_frame)
    path = Path(path)
    with ArmViewer(arm) as viewer:
        extra = None if geometry is None else geometry.points()
        floor = None if geometry is None else geometry.floor
        viewer.frame_motion(Q if goal is None else np.vstack([Q, goal_q]), extra, floor)
        if ee_path is not None:
            viewer.show_path(ee_path)
        if goal_point is not None:
            viewer.show_goal(goal_point, radius=0.045 * max(reach_of(arm.model), 0.3))
        if geometry is not None:
            viewer.show_task(geometry)
        viewer.animate(times, Q, repeat=repeat)
        html = viewer.static_html()
    if title is not None:
        html = viewer_page.add_overlay(html, title, caption, times[0], times[-1])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html, encoding="utf-8")
    return path


def _check_Q(arm: Any, Q: ArrayLike) -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    nq = arm.model.nq
    if Q.ndim != 2 or Q.shape[1] != nq or Q.shape[0] < 1:
        raise InputError(
            f"Q must have shape (n_samples, nq) = (n, {nq}) for arm {arm.name!r}, got "
            f"{Q.shape}; pass one row of joint positions per sample"
        )
    if not np.all(np.isfinite(Q)):
        raise InputError(
            f"Q holds non-finite values in rows {np.unique(np.where(~np.isfinite(Q))[0])}"
        )
    return Q


def _check_trajectory(arm: Any, times: ArrayLike, Q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    Q = _check_Q(arm, Q)
    times = np.asarray(times, dtype=float)
    if times.shape != (Q.shape[0],):
        raise InputError(
            f"times must have shape (n_samples,) = ({Q.shape[0]},) to match Q, got {times.shape}"
        )
    if len(times) < 2:
        raise InputError("an animation needs at least 2 samples; use ArmViewer.display for one")
    if not np.all(np.isfinite(times)):
        raise InputError("times must be finite")
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        raise InputError(
            f"times must be strictly increasing, but times[{k + 1}] = {times[k + 1]} <= "
            f"times[{k}] = {times[k]}"
        )
    return times, Q
