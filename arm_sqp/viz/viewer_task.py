"""A task's obstacles in a Meshcat scene: keep-out spheres and half-spaces (floor, table)."""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np

from .task_geometry import TaskGeometry

OBSTACLE_COLOR = 0xD62728
"""Red, translucent keep-out spheres (as in the figures)."""


FLOOR_COLOR = 0x8B5A2B
"""Brown, translucent half-spaces (a floor or table the frames stay above)."""


def _z_to(normal: np.ndarray) -> np.ndarray:
    """A 4x4 rotation taking the z axis to the unit vector ``normal``."""
    z = np.asarray(normal, dtype=float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return pose


def draw_obstacles(vis: meshcat.Visualizer, geometry: TaskGeometry, reach: float) -> None:
    """Each keep-out sphere of ``geometry`` as a translucent red sphere of its radius under
    ``obstacles/sphere_<k>``, each half-space as a translucent brown slab on its boundary (on
    the forbidden side, 3 ``reach`` [m] wide, 0.01 ``reach`` thick) under
    ``obstacles/half_space_<k>``."""
    for k, (center, radius) in enumerate(geometry.spheres):
        node = vis[f"obstacles/sphere_{k + 1}"]
        node.set_object(
            mg.Sphere(float(radius)),
            mg.MeshLambertMaterial(color=OBSTACLE_COLOR, opacity=0.45, transparent=True),
        )
        node.set_transform(meshcat.transformations.translation_matrix(center))
    for k, (normal, offset) in enumerate(geometry.planes):
        depth = 0.01 * reach
        node = vis[f"obstacles/half_space_{k + 1}"]
        node.set_object(
            mg.Box([3 * reach, 3 * reach, depth]),
            mg.MeshLambertMaterial(color=FLOOR_COLOR, opacity=0.35, transparent=True),
        )
        pose = _z_to(normal)
        pose[:3, 3] = (offset - 0.5 * depth) * normal
        node.set_transform(pose)


__all__ = ["FLOOR_COLOR", "OBSTACLE_COLOR", "draw_obstacles"]
