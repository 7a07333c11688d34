"""The offline Meshcat page explains itself: a title and caption, a time readout that follows
the animation, a goal marker, a camera that frames the whole motion and a floor under it.
Rendered by headless Chromium (screenshot and the DOM after the scripts ran)."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from matplotlib.colors import rgb_to_hsv

from arm_sqp import Arm
from arm_sqp.viz import viewer_page
from arm_sqp.viz.viewer import ArmViewer, write_html
from test_viewer import CHROMIUM, CHROMIUM_FLAGS, link_pixels, needs_chromium, screenshot

GOAL = np.array([np.pi / 2, 0.0])


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm.from_urdf()


def motion(n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """From hanging down and folded to straight up: the path runs below the base."""
    times = np.linspace(0.0, 3.0, n)
    Q = np.linspace([-np.pi / 2, 2.0], GOAL, n)
    return times, Q


def magenta(rgb: np.ndarray) -> np.ndarray:
    hsv = rgb_to_hsv(rgb)
    hue, sat, val = hsv[..., 0] * 360.0, hsv[..., 1], hsv[..., 2]
    return (sat > 0.35) & (val > 0.3) & (hue > 285.0) & (hue < 320.0)


def dom(page, tmp_path) -> str:
    profile = tmp_path / "profile-dom"
    profile.mkdir()
    # a longer virtual-time budget than the screenshot's: the 3 s animation must play to its
    # end even when loading the page's 0.9 MB of script is slow on a loaded machine
    flags = [f for f in CHROMIUM_FLAGS if not f.startswith("--virtual-time-budget")]
    out = subprocess.run(
        [
            CHROMIUM,
            *flags,
            "--virtual-time-budget=20000",
            f"--user-data-dir={profile}",
            "--dump-dom",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_camera_frames_every_point_of_the_motion(arm):
    _, Q = motion()
    points = viewer_page.motion_points(arm, Q)
    assert points.shape == (len(Q) * len(arm.frame_names), 3)
    position, target = viewer_page.camera_for(points, [0.15, -1.0, 0.25])
    np.testing.assert_allclose(target, 0.5 * (points.min(0) + points.max(0)))
    axis = (target - position) / np.linalg.norm(target - position)
    rays = points - position
    angles = np.degrees(np.arccos(rays @ axis / np.linalg.norm(rays, axis=1)))
    assert angles.max() < viewer_page.FOV_DEG / 2  # inside the vertical field of view
    assert angles.max() > 0.6 * viewer_page.FOV_DEG / 2  # and not lost in the distance


def test_floor_lies_under_the_lowest_point_and_at_the_base_otherwise(arm):
    _, Q = motion()
    points = viewer_page.motion_points(arm, Q)
    low = points[:, 2].min()
    assert low < -0.5  # the motion does go below the base
    assert viewer_page.floor_height(points) == pytest.approx(low - viewer_page.FLOOR_GAP)
    above = points + [0.0, 0.0, 5.0]
    assert viewer_page.floor_height(above) == 0.0
    with ArmViewer(arm) as viewer:
        assert viewer.frame_motion(Q) == pytest.approx(low - viewer_page.FLOOR_GAP)


def test_overlay_text_is_escaped_and_names_the_page():
    page = "<html><head><title>MeshCat</title></head><body></body></html>"
    out = viewer_page.add_overlay(page, "arm <b>", "OCP (16) & noise", 0.0, 8.1)
    assert "<title>arm &lt;b&gt;</title>" in out and "OCP (16) &amp; noise" in out
    assert out.index("arm-sqp-time") < out.index("</body>")
    assert viewer_page.add_camera_target(page, [0, 0, 0]) == page


@needs_chromium
def test_page_shows_title_caption_time_goal_and_the_whole_motion(arm, tmp_path):
    times, Q = motion()
    page = write_html(
        arm,
        times,
        Q,
        tmp_path / "page.html",
        ee_path="ee",
        title="two_link_arm: closed-loop NMPC, scenario nominal",
        caption="OCP (16), RK4; converged in 3.0 s",
        goal=GOAL,
    )
    text = dom(page, tmp_path)
    assert "two_link_arm: closed-loop NMPC, scenario nominal" in text
    assert "OCP (16), RK4; converged in 3.0 s" in text
    # the readout follows the animation clock: it has moved on from t = 0 and names the end.
    # (How far it got when Chromium dumps the page depends on how fast the software renderer
    # drew the frames: seen here between 2.5 s and the end, 3.00 s.)
    (readout,) = re.findall(r'id="arm-sqp-time"[^>]*>\s*t = ([0-9.]+) s of ([0-9.]+) s', text)
    assert readout[1] == "3.00" and 0.5 < float(readout[0]) <= 3.0, readout
    rgb = screenshot(page, tmp_path)
    goal = magenta(rgb)
    assert goal.sum() > 150  # the goal marker is drawn
    h, w = goal.shape
    path = (np.abs(rgb - np.array([0x22, 0xAA, 0x44]) / 255.0).max(axis=2) < 0.12) | goal
    links = link_pixels(rgb)
    drawn = path | links["orange"] | links["blue"]
    rows, cols = np.nonzero(drawn)
    # the whole motion is in the frame, away from the edges, and roughly centred
    assert rows.min() > 0.02 * h and rows.max() < 0.98 * h
    assert cols.min() > 0.02 * w and cols.max() < 0.98 * w
    assert abs(0.5 * (rows.min() + rows.max()) - h / 2) < 0.12 * h
    # the goal marker sits where the end effector ends: on the top of the arm at the goal
    assert links["blue"].sum() > 300
    goal_row = np.nonzero(goal)[0].mean()
    assert goal_row < np.nonzero(links["blue"])[0].mean()


@needs_chromium
def test_page_without_goal_has_no_marker(arm, tmp_path):
    times, Q = motion()
    page = write_html(arm, times, Q, tmp_path / "plain.html")
    assert magenta(screenshot(page, tmp_path)).sum() < 20
    assert arm.frame_position(Q[-1], "ee")[2] == pytest.approx(2.0)
