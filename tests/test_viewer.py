"""Tests of arm_sqp.viz.viewer: HTML pages rendered by headless Chromium, live server lifecycle.

The rendering test screenshots the written page and counts pixels of the links' colours
(orange link 1, blue link 2), and checks that the same count on the page without the arm is
about zero, so that it would fail on a blank or broken page.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import urllib.request
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from matplotlib.colors import rgb_to_hsv
from PIL import Image

from arm_sqp import Arm
from arm_sqp.errors import InputError, ModelError
from arm_sqp.viz.viewer import ArmViewer, visual_models, write_html

URDF = Path(__file__).resolve().parents[1] / "urdf" / "two_link.urdf"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# Flags measured to render meshcat's WebGL headless (SPEC section 6); the virtual time budget
# lets the animation finish, so the arm ends at the last sample.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1024,768",
    "--virtual-time-budget=5000",
]
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")


def make_arm(locked_joints: tuple[str, ...] = (), q_ref: np.ndarray | None = None) -> Arm:
    """The packaged arm, with ``locked_joints`` held at ``q_ref`` (full-model q) if given."""
    return Arm.from_urdf(URDF, locked_joints=locked_joints, reference_configuration=q_ref)


@pytest.fixture
def arm():
    return make_arm()


def trajectory(n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    times = np.linspace(0.0, 2.0, n)
    Q = np.linspace([-1.0, -0.5], [np.pi / 2, 0.0], n)
    return times, Q


def meshcat_servers() -> list[int]:
    """Pids of live meshcat server processes started by this test process."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, ppid = fields[0], int(fields[1])
        server = b"arm_sqp.viz.viewer_server" in cmdline or b"meshcat.servers.zmqserver" in cmdline
        if ppid == os.getpid() and state != "Z" and server:
            pids.append(int(entry.name))
    return pids


def screenshot(html: Path, tmp_path: Path) -> np.ndarray:
    """Render ``html`` in headless Chromium; RGB image as floats in [0, 1], shape (h, w, 3).

    A browser that hangs (once in CI, a 180 s timeout on a page that renders in 2 s in every
    other run) is started once more with a fresh profile: the hang is the browser's, not the
    page's, and a second hang still fails the test."""
    png = html.with_suffix(".png")
    for attempt in range(2):
        profile = tmp_path / f"profile-{html.stem}-{attempt}"
        profile.mkdir()
        png.unlink(missing_ok=True)
        try:
            result = subprocess.run(
                [
                    CHROMIUM,
                    *CHROMIUM_FLAGS,
                    f"--user-data-dir={profile}",
                    f"--screenshot={png}",
                    html.resolve().as_uri(),
                ],
                capture_output=True,
                text=True,
                timeout=120,
                check=False,
            )
            break
        except subprocess.TimeoutExpired:
            if attempt == 1:
                raise
    assert result.returncode == 0 and png.exists(), result.stderr[-2000:]
    with Image.open(png) as image:
        return np.asarray(image.convert("RGB"), dtype=float) / 255.0


def link_pixels(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Masks of pixels with the hue of each link (orange ~25 deg, blue ~218 deg), any shading."""
    hsv = rgb_to_hsv(rgb)
    hue, sat, val = hsv[..., 0] * 360.0, hsv[..., 1], hsv[..., 2]
    vivid = (sat > 0.5) & (val > 0.15)
    return {
        "orange": vivid & (hue > 12.0) & (hue < 40.0),
        "blue": vivid & (hue > 205.0) & (hue < 232.0),
    }


@needs_chromium
def test_html_page_shows_the_arm_and_blank_page_does_not(arm, tmp_path):
    times, Q = trajectory()
    page = write_html(arm, times, Q, tmp_path / "arm.html", ee_path="ee")
    assert meshcat_servers() == []
    html = page.read_text(encoding="utf-8")
    assert '<script src="http' not in html
    assert not re.search(r"<(script|link)[^>]*(src|href)=[\"']?(https?:)?//", html)

    # The same scene (camera, background, grid, path) without the arm.
    with ArmViewer(arm) as viewer:
        viewer.vis["arm"].delete()
        blank = tmp_path / "blank.html"
        blank.write_text(viewer.static_html(), encoding="utf-8")

    drawn = link_pixels(screenshot(page, tmp_path))
    empty = link_pixels(screenshot(blank, tmp_path))
    counts = {name: int(mask.sum()) for name, mask in drawn.items()}
    blank_counts = {name: int(mask.sum()) for name, mask in empty.items()}
    print(f"link pixels: arm page {counts}, blank page {blank_counts}")
    # Each link covers over a thousand pixels at 1024 x 768; the blank page none.
    assert min(counts.values()) > 500, counts
    assert max(blank_counts.values()) < 20, blank_counts

    # The animation has played to its end: q = (pi/2, 0), the arm straight up, blue above
    # orange in one column, and well inside the picture (the camera frames the whole motion,
    # so that column is where the base is, not necessarily the middle one).
    rows = {name: np.nonzero(mask)[0] for name, mask in drawn.items()}
    cols = {name: np.nonzero(mask)[1] for name, mask in drawn.items()}
    height, width = drawn["blue"].shape
    assert rows["blue"].mean() < rows["orange"].mean()
    assert abs(cols["blue"].mean() - cols["orange"].mean()) < 0.05 * width
    for name in drawn:
        assert 0.1 * width < cols[name].mean() < 0.9 * width
        assert rows[name].min() > 0.02 * height and rows[name].max() < 0.98 * height


def test_live_viewer_serves_the_page_and_its_server_ends(arm):
    with ArmViewer(arm) as viewer:
        proc = viewer.server_proc
        assert proc is not None and proc.poll() is None
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/static/", viewer.url), viewer.url
        viewer.display(np.array([0.3, -0.2]))
        viewer.animate(*trajectory(5), repeat=2)
        no_proxy = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        with no_proxy.open(viewer.url, timeout=10) as response:
            assert response.status == 200
            assert b"MeshCat" in response.read()
        # A second viewer on the same server does not own it: closing it leaves it running.
        with ArmViewer(arm, zmq_url=viewer.vis.window.zmq_url) as guest:
            assert guest.server_proc is None
            assert guest.url == viewer.url
            guest.display(np.zeros(2))
        assert proc.poll() is None
    assert proc.poll() is not None
    assert meshcat_servers() == []
    viewer.close()  # closing twice is harmless


def test_connecting_to_no_server_is_a_clear_error(arm):
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(InputError, match="no meshcat server"):
        ArmViewer(arm, zmq_url=f"tcp://127.0.0.1:{port}")


@pytest.mark.parametrize(
    ("times", "Q", "match"),
    [
        (np.linspace(0, 1, 20), np.zeros((20, 3)), r"shape \(n_samples, nq\)"),
        (np.linspace(0, 1, 20), np.zeros(20), r"shape \(n_samples, nq\)"),
        (np.linspace(0, 1, 20), np.zeros((2, 20)), r"shape \(n_samples, nq\)"),
        (np.linspace(0, 1, 19), np.zeros((20, 2)), "match Q"),
        (np.r_[0.0, 1.0, 1.0], np.zeros((3, 2)), "strictly increasing"),
        (np.r_[0.0, np.nan, 2.0], np.zeros((3, 2)), "finite"),
        (np.r_[0.0, 1.0], np.array([[0.0, 0.0], [np.inf, 0.0]]), "non-finite"),
        (np.r_[0.0], np.zeros((1, 2)), "at least 2 samples"),
    ],
)
def test_bad_trajectory_raises_input_error(arm, tmp_path, times, Q, match):
    with pytest.raises(InputError, match=match):
        write_html(arm, times, Q, tmp_path / "bad.html")
    assert not (tmp_path / "bad.html").exists()
    assert meshcat_servers() == []


def test_bad_configuration_raises_input_error(arm):
    with ArmViewer(arm) as viewer:
        with pytest.raises(InputError, match=r"shape \(2,\)"):
            viewer.display(np.zeros(3))
        with pytest.raises(InputError):
            viewer.animate([0.0, 1.0], np.zeros((2, 1)))
        with pytest.raises(InputError):
            viewer.show_path(np.zeros((4, 2)))


def test_reduced_visual_model_follows_the_locked_joint():
    q2 = 0.3
    full = make_arm()
    reduced = make_arm(locked_joints=("joint2",), q_ref=np.array([0.0, q2]))
    visual = visual_models(reduced)
    assert reduced.model.nq == 1
    data, gdata = reduced.model.createData(), pin.GeometryData(visual)
    q1 = -0.7
    pin.forwardKinematics(reduced.model, data, np.array([q1]))
    pin.updateGeometryPlacements(reduced.model, data, visual, gdata)
    ee_visual = gdata.oMg[visual.getGeometryId("ee_0")].translation
    expected = full.frame_position(np.array([q1, q2]), "ee")
    # The URDF's convention: [cos q1 + cos(q1 + q2), sin q1 + sin(q1 + q2)] in world (x, z).
    np.testing.assert_allclose(
        expected[[0, 2]], [np.cos(q1) + np.cos(q1 + q2), np.sin(q1) + np.sin(q1 + q2)], atol=1e-12
    )
    np.testing.assert_allclose(ee_visual, expected, atol=1e-12)


def test_visual_model_must_match_arm_model():
    arm = make_arm()
    arm.locked_joints = ("joint2",)  # arm.model was not reduced: inconsistent description
    with pytest.raises(ModelError, match="does not match arm.model"):
        visual_models(arm)
    arm.locked_joints = ("elbow",)
    with pytest.raises(ModelError, match="elbow"):
        visual_models(arm)
