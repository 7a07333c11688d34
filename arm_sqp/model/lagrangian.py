"""The report's two-link arm in closed form (its eq. 8), vectorised over a batch of states.

::

    B = [[b1 + b2 cos q2,  b3 + b4 cos q2],
         [b3 + b4 cos q2,  b5           ]]
    C = -c1 sin q2 * [[dq2, dq1 + dq2],
                      [-dq1, 0       ]]
    G = [g1 cos q1 + g2 cos(q1 + q2),  g2 cos(q1 + q2)]

Sign of c1 (a choice the report leaves open, settled by a test): with this C the physical arm
has ``c1 = +m_l2 a1 l2 = +25``; then ``dB/dt - 2C`` is skew-symmetric and the unforced motion
conserves energy.  Table I prints ``c1 = -25``, which flips the Coriolis/centrifugal terms and
injects or removes energy.  ``LagrangianArm()`` uses Table I's (rounded) numbers with the
physical sign; :meth:`LagrangianArm.table_i` gives Table I as printed and
:meth:`LagrangianArm.exact` the unrounded values that the packaged URDF reproduces.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from .base import ArmModel, as_batch

_VMAX = 1.5 * np.pi  # rad/s, the report's velocity bound
_UMAX = 1000.0  # Nm, the report's torque bound


@dataclass(frozen=True, eq=False)
class LagrangianArm(ArmModel):
    """Closed-form two-link planar arm of the report.

    Parameters
    ----------
    b1, b2, b3, b4, b5 : float
        Inertia parameters [kg m^2] of ``B(q)`` (Table I by default).
    c1 : float
        Coriolis parameter [kg m^2]; ``+25`` is the physical sign (see module docstring).
    g1, g2 : float
        Gravity parameters [Nm].
    a1, a2 : float
        Link lengths [m] for the end-effector position (the report's l1, l2 = 0.5 m are the
        centre-of-mass distances; the arm reaches 2 m).
    velocity_limit, effort_limit : array of 2 floats
        Bounds [rad/s], [Nm]; the report's 3 pi / 2 and 1000 by default.
    """

    b1: float = 200.0
    b2: float = 50.0
    b3: float = 23.5
    b4: float = 25.0
    b5: float = 122.5
    c1: float = 25.0
    g1: float = 784.8
    g2: float = 245.3
    a1: float = 1.0
    a2: float = 1.0
    velocity_limit: np.ndarray = field(default_factory=lambda: np.full(2, _VMAX))
    effort_limit: np.ndarray = field(default_factory=lambda: np.full(2, _UMAX))

    nq = 2
    name = "two_link_closed_form"
    joint_names = ("joint1", "joint2")

    def __post_init__(self) -> None:
        for key in ("b1", "b2", "b3", "b4", "b5", "c1", "g1", "g2", "a1", "a2"):
            value = getattr(self, key)
            if not np.isfinite(value):
                raise InputError(f"LagrangianArm parameter {key} must be finite, got {value}")
        # B is positive definite for every q2 iff b1 - |b2| > 0 and det > 0 at cos q2 = +-1.
        for c2 in (-1.0, 1.0):
            b11, b12 = self.b1 + self.b2 * c2, self.b3 + self.b4 * c2
            if b11 <= 0 or b11 * self.b5 - b12 * b12 <= 0:
                raise InputError(
                    f"LagrangianArm parameters give an inertia matrix that is not positive "
                    f"definite at cos(q2) = {c2:+.0f}: b11 = {b11}, det = {b11 * self.b5 - b12**2}"
                )
        for key in ("velocity_limit", "effort_limit"):
            arr = np.array(getattr(self, key), dtype=float).reshape(-1)
            if arr.shape != (2,) or np.any(arr <= 0) or np.any(np.isnan(arr)):
                raise InputError(f"LagrangianArm {key} must be two positive numbers, got {arr}")
            object.__setattr__(self, key, arr)

    @property
    def position_lower(self) -> np.ndarray:
        """Joint angles are unbounded in the report."""
        return np.full(2, -np.inf)

    @property
    def position_upper(self) -> np.ndarray:
        return np.full(2, np.inf)

    # -- constructors ----------------------------------------------------------------------
    @classmethod
    def table_i(cls) -> LagrangianArm:
        """Table I exactly as printed, including its sign ``c1 = -25`` (not energy-conserving)."""
        return cls(c1=-25.0)

    @classmethod
    def exact(cls) -> LagrangianArm:
        """Unrounded values of Siciliano's arm (b1 = 200.01, g2 = 245.25, c1 = +25).

        These are what the packaged URDF with its armature reproduces.
        """
        return cls(b1=200.01, g2=245.25)

    def with_parameters(self, **changes) -> LagrangianArm:
        """A copy with some parameters changed, e.g. ``with_parameters(b1=180, b2=45)``."""
        return replace(self, **changes)

    # -- joint-space terms -----------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        q_b, single = as_batch(q, 2, "q")
        c2 = np.cos(q_b[:, 1])
        off = self.b3 + self.b4 * c2
        M = np.empty((q_b.shape[0], 2, 2))
        M[:, 0, 0] = self.b1 + self.b2 * c2
        M[:, 0, 1] = off
        M[:, 1, 0] = off
        M[:, 1, 1] = self.b5
        return M[0] if single else M

    def coriolis_matrix(self, q, v) -> np.ndarray:
        q_b, single = as_batch(q, 2, "q")
        v_b, _ = as_batch(v, 2, "v")
        h = -self.c1 * np.sin(q_b[:, 1])
        C = np.zeros((max(q_b.shape[0], v_b.shape[0]), 2, 2))
        C[:, 0, 0] = h * v_b[:, 1]
        C[:, 0, 1] = h * (v_b[:, 0] + v_b[:, 1])
        C[:, 1, 0] = -h * v_b[:, 0]
        return C[0] if single else C

    def gravity(self, q) -> np.ndarray:
        q_b, single = as_batch(q, 2, "q")
        c12 = np.cos(q_b[:, 0] + q_b[:, 1])
        G = np.stack([self.g1 * np.cos(q_b[:, 0]) + self.g2 * c12, self.g2 * c12], axis=1)
        return G[0] if single else G

    # -- frame kinematics -------------------------------------------------------------------
    # The frames of the packaged URDF, in Pinocchio's order, each at one of three points: the
    # base (0), the elbow (1, a1 along link 1) and the tip (2, a2 further along link 2).  The
    # arm moves in the world x-z plane: p = [x, 0, z].
    frame_names = ("universe", "base_link", "joint1", "link1", "joint2", "link2", "ee_fixed",
                   "ee", "motor2_mount", "motor2")  # fmt: skip
    ee_frame = "ee"
    _FRAME_POINT = (0, 0, 0, 0, 1, 1, 2, 2, 1, 1)

    def _frame_terms(self, Q: np.ndarray, ids: tuple[int, ...], order: int, V=None) -> tuple:
        K = Q.shape[0]
        c1, s1 = np.cos(Q[:, 0]), np.sin(Q[:, 0])
        c12, s12 = np.cos(Q[:, 0] + Q[:, 1]), np.sin(Q[:, 0] + Q[:, 1])
        points = [self._FRAME_POINT[i] for i in ids]
        P = np.zeros((K, 3, 3))  # node, point, xyz
        P[:, 1, 0], P[:, 1, 2] = self.a1 * c1, self.a1 * s1
        P[:, 2, 0], P[:, 2, 2] = P[:, 1, 0] + self.a2 * c12, P[:, 1, 2] + self.a2 * s12
        if order == 0:
            return (P[:, points],)
        J = np.zeros((K, 3, 3, 2))  # dp/dq: node, point, xyz, joint
        J[:, 1, 0, 0], J[:, 1, 2, 0] = -P[:, 1, 2], P[:, 1, 0]
        J[:, 2, 0, 1], J[:, 2, 2, 1] = -self.a2 * s12, self.a2 * c12
        J[:, 2, 0, 0], J[:, 2, 2, 0] = -P[:, 2, 2], P[:, 2, 0]
        if order == 1:
            return P[:, points], J[:, points]
        pdot = np.einsum("kpij,kj->kpi", J, V)
        # d(J v)/dq: the elbow turns with q1 at rate v1, link 2 with q1 + q2 at v1 + v2
        v1, w = V[:, 0], V[:, 0] + V[:, 1]
        H = np.zeros((K, 3, 3, 2))
        H[:, 1, 0, 0], H[:, 1, 2, 0] = -self.a1 * c1 * v1, -self.a1 * s1 * v1
        H[:, 2, 0, 1], H[:, 2, 2, 1] = -self.a2 * c12 * w, -self.a2 * s12 * w
        H[:, 2, 0, 0], H[:, 2, 2, 0] = H[:, 1, 0, 0] + H[:, 2, 0, 1], H[:, 1, 2, 0] + H[:, 2, 2, 1]
        return pdot[:, points], H[:, points], J[:, points]

    def _skeleton(self, q: np.ndarray) -> list[np.ndarray]:
        P = self._frame_terms(q[None], (0, 4, 7), 0)[0][0]
        return list(P)

    def _energy(self, q: np.ndarray, v: np.ndarray) -> float:
        # The potential with G = dV/dq: V = g1 sin q1 + g2 sin(q1 + q2).
        M = self.mass_matrix(q)
        return float(0.5 * v @ M @ v + self.g1 * np.sin(q[0]) + self.g2 * np.sin(q[0] + q[1]))

    # -- batched state derivative ----------------------------------------------------------
    def _terms(self, x: np.ndarray, u: np.ndarray) -> dict:
        """Shared sub-expressions of ddq and its Jacobians (batched over rows of x)."""
        q1, q2, v1, v2 = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        s2, c2 = np.sin(q2), np.cos(q2)
        s1, c1_ = np.sin(q1), np.cos(q1)
        s12, c12 = np.sin(q1 + q2), np.cos(q1 + q2)
        m11 = self.b1 + self.b2 * c2
        m12 = self.b3 + self.b4 * c2
        m22 = self.b5
        det = m11 * m22 - m12 * m12
        # inverse of the 2x2 inertia matrix
        i11, i12, i22 = m22 / det, -m12 / det, m11 / det
        w = 2.0 * v1 * v2 + v2 * v2
        h1 = -self.c1 * s2 * w  # (C dq)_1
        h2 = self.c1 * s2 * v1 * v1  # (C dq)_2
        r1 = u[:, 0] - h1 - self.g1 * c1_ - self.g2 * c12
        r2 = u[:, 1] - h2 - self.g2 * c12
        a1 = i11 * r1 + i12 * r2
        a2 = i12 * r1 + i22 * r2
        return dict(s1=s1, s2=s2, c2=c2, s12=s12, i11=i11, i12=i12, i22=i22, w=w, a1=a1, a2=a2)

    def _f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        t = self._terms(x, u)
        return np.stack([x[:, 2], x[:, 3], t["a1"], t["a2"]], axis=1)

    def _f_jac(self, x: np.ndarray, u: np.ndarray):
        t = self._terms(x, u)
        n = x.shape[0]
        v1, v2, s2, c2 = x[:, 2], x[:, 3], t["s2"], t["c2"]
        i11, i12, i22 = t["i11"], t["i12"], t["i22"]
        a1, a2 = t["a1"], t["a2"]
        g2s12 = self.g2 * t["s12"]
        # d r / d q  (r = u - C dq - G)
        dr1_dq1 = self.g1 * t["s1"] + g2s12
        dr1_dq2 = self.c1 * c2 * t["w"] + g2s12
        dr2_dq1 = g2s12
        dr2_dq2 = -self.c1 * c2 * v1 * v1 + g2s12
        # d ddq / d q2 also has -B^-1 (dB/dq2) ddq
        dm11, dm12 = -self.b2 * s2, -self.b4 * s2
        e1 = dr1_dq2 - (dm11 * a1 + dm12 * a2)
        e2 = dr2_dq2 - dm12 * a1
        # d r / d dq
        dr1_dv1 = self.c1 * s2 * 2.0 * v2
        dr1_dv2 = self.c1 * s2 * 2.0 * (v1 + v2)
        dr2_dv1 = -self.c1 * s2 * 2.0 * v1
        f = np.empty((n, 4))
        f[:, 0], f[:, 1], f[:, 2], f[:, 3] = v1, v2, a1, a2
        A = np.zeros((n, 4, 4))
        A[:, 0, 2] = 1.0
        A[:, 1, 3] = 1.0
        A[:, 2, 0] = i11 * dr1_dq1 + i12 * dr2_dq1
        A[:, 3, 0] = i12 * dr1_dq1 + i22 * dr2_dq1
        A[:, 2, 1] = i11 * e1 + i12 * e2
        A[:, 3, 1] = i12 * e1 + i22 * e2
        A[:, 2, 2] = i11 * dr1_dv1 + i12 * dr2_dv1
        A[:, 3, 2] = i12 * dr1_dv1 + i22 * dr2_dv1
        A[:, 2, 3] = i11 * dr1_dv2
        A[:, 3, 3] = i12 * dr1_dv2
        Bu = np.zeros((n, 4, 2))
        Bu[:, 2, 0] = i11
        Bu[:, 2, 1] = i12
        Bu[:, 3, 0] = i12
        Bu[:, 3, 1] = i22
        return f, A, Bu
