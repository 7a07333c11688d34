"""Framing and labelling of a recorded motion: camera, floor and the offline page's overlay.

:mod:`arm_sqp.viz.viewer` draws with Meshcat; this module holds the geometry and HTML it needs and
nothing of Meshcat itself:

* :func:`motion_points` -- every joint origin and frame of an arm along a trajectory (the
  points that must stay in view and above the floor);
* :func:`camera_for` -- a camera placement that frames those points: the target is the
  centre of their bounding box, the distance fits the bounding sphere into meshcat's
  75 degree vertical field of view with a margin;
* :func:`floor_height` -- the floor (meshcat's grid) just below the lowest point of the
  motion and of the base, so that no part of the path runs below it; the arm's base then
  stands on a pedestal down to that floor;
* :func:`add_overlay` -- a title, a caption and a time readout written into the
  self-contained page (HTML-escaped, no external resources);
* :func:`add_camera_target` -- the point the page's orbit controls look at (meshcat 0.3.2
  has no command for it; without it the camera looks at the world origin).
"""

from __future__ import annotations

import html as html_lib
import json

import numpy as np
from numpy.typing import ArrayLike

FOV_DEG = 75.0
"""Vertical field of view of meshcat's default perspective camera [deg]."""
MARGIN = 1.15
"""Distance factor beyond an exact fit of the bounding sphere."""
FLOOR_GAP = 0.02
"""Gap between the lowest point of the motion and the floor [m]."""


def motion_points(arm, Q: ArrayLike) -> np.ndarray:
    """World positions of every frame of ``arm`` (``arm.frame_names``: the joint origins are
    among them) for each row of ``Q`` (n_samples, nq) [rad or m]; shape
    (n_samples * len(arm.frame_names), 3) [m]."""
    return arm.frame_position(np.asarray(Q, dtype=float), arm.frame_names).reshape(-1, 3)


def camera_for(
    points: ArrayLike, direction: ArrayLike, min_radius: float = 0.3
) -> tuple[np.ndarray, np.ndarray]:
    """``(position, target)`` [m] of a camera looking along ``-direction`` that frames
    ``points`` (n, 3): target at the centre of their bounding box, distance fitting their
    bounding sphere (at least ``min_radius`` [m]) into :data:`FOV_DEG`."""
    points = np.asarray(points, dtype=float)
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = 0.5 * (lo + hi)
    radius = max(float(np.max(np.linalg.norm(points - target, axis=1))), min_radius)
    unit = np.asarray(direction, dtype=float)
    unit = unit / np.linalg.norm(unit)
    distance = MARGIN * radius / np.sin(np.radians(FOV_DEG) / 2)
    return target + distance * unit, target


def floor_height(points: ArrayLike, base_z: float = 0.0) -> float:
    """World z [m] of a floor under every point (and under the base at ``base_z``)."""
    low = min(float(np.min(np.asarray(points, dtype=float)[:, 2])), float(base_z))
    return low - FLOOR_GAP if low < base_z else float(base_z)


_OVERLAY = """
<div id="arm-sqp-caption" style="position:absolute;left:12px;bottom:12px;max-width:70vw;
 font:14px/1.35 'Liberation Sans',Arial,sans-serif;color:#111;background:rgba(255,255,255,.82);
 padding:8px 12px;border-radius:6px;pointer-events:none">
 <div style="font-weight:bold;font-size:16px">{title}</div>
 <div>{caption}</div>
 <div id="arm-sqp-time" style="font:bold 15px monospace;margin-top:4px">t = {t0:.2f} s</div>
</div>
<script>
(function () {{
  const start = {t0_json}, end = {t1_json};
  const readout = document.getElementById("arm-sqp-time");
  let started = false;
  function show() {{
    const a = (typeof viewer !== "undefined") ? viewer.animator : null;
    let t = 0;
    if (a) {{
      if (a.playing) {{ started = true; }}
      t = a.actions && a.actions.length
        ? a.actions.reduce((m, x) => Math.max(m, x.time), 0) : (a.time || 0);
      if (!a.playing && started) {{ t = end - start; }}
    }}
    readout.textContent = "t = " + (start + t).toFixed(2) + " s of " + end.toFixed(2) + " s";
  }}
  function frame() {{ show(); requestAnimationFrame(frame); }}  // in step with the 3D view
  frame();
}})();
</script>
"""


def add_overlay(page: str, title: str, caption: str, t_start: float, t_end: float) -> str:
    """``page`` with a title, a caption and a time readout ``t = ... s of t_end s`` [s]
    overlaid at the top left (the readout follows meshcat's animation clock)."""
    block = _OVERLAY.format(
        title=html_lib.escape(title),
        caption=html_lib.escape(caption),
        t0=t_start,
        t0_json=json.dumps(float(t_start)),
        t1_json=json.dumps(float(t_end)),
    )
    page = page.replace("<title>MeshCat</title>", f"<title>{html_lib.escape(title)}</title>", 1)
    at = page.rfind("</body>")
    return page + block if at < 0 else page[:at] + block + page[at:]


def add_camera_target(page: str, target: ArrayLike) -> str:
    """``page`` whose orbit controls look at ``target`` (3,) [m, world z-up] once loaded."""
    t = np.asarray(target, dtype=float)
    if not np.any(t):
        return page
    three = json.dumps([float(t[0]), float(t[2]), float(-t[1])])  # z-up world -> three.js
    script = f"""
<script>
(function () {{
  const target = {three};
  function aim() {{
    if (typeof viewer === "undefined" || !viewer.controls) {{ return false; }}
    viewer.controls.target.set(target[0], target[1], target[2]);
    viewer.controls.update();
    viewer.set_dirty();
    return true;
  }}
  let tries = 0;
  const timer = setInterval(() => {{ if (aim() && ++tries > 20) {{ clearInterval(timer); }} }}, 25);
}})();
</script>
"""
    at = page.rfind("</body>")
    return page + script if at < 0 else page[:at] + script + page[at:]
