"""Targets and obstacles in the figures and the Meshcat page: :class:`TaskGeometry` read from
an OCP's terms, what the end-effector plane draws of it, and the scene the offline page holds
(decoded from the page's own meshcat commands)."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack
from matplotlib.patches import Circle

from arm_sqp import Arm, InputError
from arm_sqp.ocp import ee_goal_ocp
from arm_sqp.viz import plots
from arm_sqp.viz.task_geometry import TaskGeometry, plane_section
from arm_sqp.viz.viewer import write_html

X0 = np.array([-5.0, -4.0, 0.0, 0.0])
TARGET = (1.2, 0.0, 1.2)


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm.from_urdf()


@pytest.fixture(scope="module")
def geometry(arm) -> TaskGeometry:
    ocp = ee_goal_ocp(arm, TARGET, x0=X0, obstacles=[(0.4, 0.0, 1.45, 0.2)], floor=-0.9)
    return TaskGeometry.from_ocp(ocp)


def scene(html: str) -> dict[str, list[dict]]:
    """The meshcat commands embedded in an offline page, by scene path."""
    out: dict[str, list[dict]] = {}
    for blob in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html):
        command = umsgpack.unpackb(base64.b64decode(blob))
        out.setdefault(command.get("path", ""), []).append(command)
    return out


def translation(commands: list[dict]) -> np.ndarray:
    (move,) = [c for c in commands if c["type"] == "set_transform"]
    return np.asarray(move["matrix"], dtype=float).reshape(4, 4).T[:3, 3]  # column-major


def test_geometry_is_read_from_the_ocp_terms(geometry):
    np.testing.assert_array_equal(geometry.target, TARGET)
    assert geometry.frame == "ee"
    ((center, radius),) = geometry.spheres
    np.testing.assert_array_equal(center, [0.4, 0.0, 1.45])
    assert radius == 0.2
    assert geometry.floor == -0.9
    assert TaskGeometry().empty and not geometry.empty
    # what a figure of each plane draws: the floor only where its normal lies in the plane
    xz, xy = plane_section(geometry, "xz"), plane_section(geometry, "xy")
    np.testing.assert_array_equal(xz["circles"][0][0], [0.4, 1.45])
    np.testing.assert_array_equal(xy["circles"][0][0], [0.4, 0.0])
    assert len(xz["lines"]) == 1 and xy["lines"] == []


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"target": (1.0, np.nan, 0.0)}, "target must be a finite point"),
        ({"spheres": [((0, 0, 1), -0.1)]}, "radius must be positive"),
        ({"spheres": [((0, 0), 0.1)]}, "center must be a finite point"),
        ({"planes": [((0, 0, 0), 1.0)]}, "non-zero normal"),
    ],
)
def test_bad_geometry_is_refused(kw, message):
    with pytest.raises(InputError, match=message):
        TaskGeometry(**kw)


def test_ee_plane_draws_target_obstacle_and_floor(arm, geometry):
    t = np.linspace(0.0, 2.0, 21)
    Q = np.linspace(X0[:2], [-6.06, -5.17], 21)
    run = plots.Trajectory(t, np.hstack([Q, np.zeros_like(Q)]), np.zeros((20, 2)), "run")
    fig = plots.plot_ee_plane(run, arm, "xz", geometry=geometry)
    (ax,) = fig.axes
    (circle,) = [p for p in ax.patches if isinstance(p, Circle)]
    np.testing.assert_allclose(circle.center, (0.4, 1.45))
    assert circle.radius == 0.2 and circle.get_label() == "obstacle"
    lines = {line.get_label(): line for line in ax.lines}
    target = lines["end-effector target"]
    assert (target.get_xdata()[0], target.get_ydata()[0]) == (1.2, 1.2)
    floor = lines["floor"]  # an infinite line through z = -0.9, horizontal
    (x1, z1), (x2, z2) = floor._xy1, floor._xy2
    assert z1 == z2 == pytest.approx(-0.9) and x1 != x2
    low, high = ax.get_ylim()
    assert low < -0.9 < high and high > 1.65  # the floor and the sphere's top are in view
    # the path drawn is the end effector's, by the model's kinematics
    np.testing.assert_allclose(lines["run"].get_ydata(), arm.frame_position(Q, "ee")[:, 2])
    # in the x-y plane the floor is not a line: only the sphere and the target are drawn
    (ax_xy,) = plots.plot_ee_plane(run, arm, "xy", geometry=geometry).axes
    assert "floor" not in {line.get_label() for line in ax_xy.lines}
    assert sum(isinstance(p, Circle) for p in ax_xy.patches) == 1


def test_offline_page_holds_the_target_obstacle_and_floor(arm, geometry, tmp_path):
    t = np.linspace(0.0, 1.0, 6)
    Q = np.linspace(X0[:2], [-6.06, -5.17], 6)
    page = write_html(arm, t, Q, tmp_path / "page.html", ee_path="ee", geometry=geometry)
    commands = scene(page.read_text())
    sphere = commands["/meshcat/obstacles/sphere_1"]
    (obj,) = [c for c in sphere if c["type"] == "set_object"]
    assert obj["object"]["geometries"][0]["radius"] == 0.2
    np.testing.assert_allclose(translation(sphere), [0.4, 0.0, 1.45])
    np.testing.assert_allclose(translation(commands["/meshcat/target"]), TARGET)
    floor = commands["/meshcat/obstacles/half_space_1"]
    (box,) = [c for c in floor if c["type"] == "set_object"]
    depth = box["object"]["geometries"][0]["depth"]
    # the slab lies below the floor height, its top face on it
    assert translation(floor)[2] + depth / 2 == pytest.approx(-0.9)
    # the grid (the drawn floor) is at the task's floor, below the motion
    assert translation(commands["/Grid"])[2] == pytest.approx(-0.9)
    plain = scene(write_html(arm, t, Q, tmp_path / "plain.html").read_text())
    assert not [p for p in plain if "obstacles" in p or p.endswith("/target")]
