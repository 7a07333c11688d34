"""What the figures and the Meshcat page draw besides the arm: end-effector targets, obstacles.

A :class:`TaskGeometry` is plain validated data in world coordinates [m]: the end-effector
target point, keep-out spheres ``(center, radius)`` and half-spaces ``n' p >= offset`` (a
floor is the half-space with ``n = (0, 0, 1)``).  :meth:`TaskGeometry.from_ocp` reads it from
an OCP's cost and constraint terms (:mod:`arm_sqp.ocp.terms`), so a figure shows exactly the
geometry the solver was given.  :func:`plane_section` gives what a 2-D figure draws of each
piece in a world plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

_AXES = {"x": 0, "y": 1, "z": 2}


def _point(value, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be a finite point (x, y, z) [m], got {value!r:.80}")
    return arr


@dataclass(frozen=True, eq=False)
class TaskGeometry:
    """Targets and obstacles of a task, in the world frame [m].

    Parameters
    ----------
    target : array (3,), optional
        End-effector target point [m].
    spheres : sequence of (center (3,), radius)
        Keep-out spheres [m]; radius > 0.
    planes : sequence of (normal (3,), offset)
        Half-spaces ``normal' p >= offset`` the frames must stay in (normal normalised here).
    frame : str, optional
        The frame the target and the obstacles apply to (for labels).
    """

    target: np.ndarray | None = None
    spheres: tuple = ()
    planes: tuple = ()
    frame: str | None = None

    def __post_init__(self) -> None:
        setv = object.__setattr__
        if self.target is not None:
            setv(self, "target", _point(self.target, "target"))
        spheres = []
        for k, item in enumerate(self.spheres):
            center, radius = item
            radius = float(radius)
            if not (np.isfinite(radius) and radius > 0):
                raise InputError(f"sphere {k + 1}: radius must be positive [m], got {radius:g}")
            spheres.append((_point(center, f"sphere {k + 1}'s center"), radius))
        setv(self, "spheres", tuple(spheres))
        planes = []
        for k, item in enumerate(self.planes):
            normal, offset = item
            n = _point(normal, f"half-space {k + 1}'s normal")
            size = float(np.linalg.norm(n))
            if size == 0 or not np.isfinite(float(offset)):
                raise InputError(
                    f"half-space {k + 1}: needs a non-zero normal and a finite offset, got "
                    f"{n.tolist()} and {offset!r}"
                )
            planes.append((n / size, float(offset) / size))
        setv(self, "planes", tuple(planes))

    @property
    def empty(self) -> bool:
        """Nothing to draw."""
        return self.target is None and not self.spheres and not self.planes

    @property
    def floor(self) -> float | None:
        """Height [m] of the highest floor (a half-space with normal +z), or None."""
        heights = [off for n, off in self.planes if np.allclose(n, (0.0, 0.0, 1.0))]
        return max(heights) if heights else None

    def points(self) -> np.ndarray:
        """Points that a view must contain: the target and each sphere's extreme points
        along the world axes, shape (n, 3) [m] (possibly empty)."""
        out = [] if self.target is None else [self.target]
        for center, radius in self.spheres:
            out.extend(center + radius * s * e for e in np.eye(3) for s in (-1.0, 1.0))
        return np.array(out).reshape(-1, 3)

    @classmethod
    def from_ocp(cls, ocp) -> TaskGeometry:
        """The frame-position target, keep-out spheres and half-spaces of ``ocp``'s terms.

        The target is that of the first terminal frame-position cost (else the first running
        one); spheres and half-spaces are every :class:`~arm_sqp.ocp.terms.KeepOutSphere`
        and :class:`~arm_sqp.ocp.terms.HalfSpace` constraint.
        """
        from ..ocp.terms import FramePositionCost, HalfSpace, KeepOutSphere

        costs = [t for t in ocp.cost_terms() if isinstance(t, FramePositionCost)]
        costs.sort(key=lambda t: t.stage != "terminal")
        target = costs[0].target if costs else None
        frame = costs[0].frame if costs else None
        spheres, planes = [], []
        for term in ocp.constraint_terms():
            if isinstance(term, KeepOutSphere):
                spheres.append((term.center, term.radius))
            elif isinstance(term, HalfSpace):
                planes.append((term.normal, term.offset))
        frame = frame or getattr(ocp.model, "ee_frame", None)
        return cls(target=target, spheres=tuple(spheres), planes=tuple(planes), frame=frame)


def plane_section(geometry: TaskGeometry, plane: str) -> dict:
    """What a figure of the world ``plane`` (``"xz"``, ``"xy"``, ``"yz"``) draws.

    Returns
    -------
    dict
        ``target``: (2,) or None; ``circles``: [(center (2,), radius)], each sphere's outline
        seen along the third axis (its silhouette, exact whatever the sphere's depth);
        ``lines``: [(normal (2,), offset)] for the half-spaces whose normal lies in the
        plane (their boundary is a line there: ``normal' (a, b) = offset``); half-spaces
        tilted out of the plane are left out.
    """
    a, b = _AXES[plane[0]], _AXES[plane[1]]
    c = 3 - a - b
    target = None if geometry.target is None else geometry.target[[a, b]]
    circles = [(center[[a, b]], radius) for center, radius in geometry.spheres]
    lines = [(n[[a, b]], off) for n, off in geometry.planes if abs(n[c]) < 1e-12]
    return {"target": target, "circles": circles, "lines": lines}


__all__ = ["TaskGeometry", "plane_section"]
