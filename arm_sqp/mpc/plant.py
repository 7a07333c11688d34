"""The simulated plant: its own model instance, fine integration, measurement noise.

The plant is deliberately separate from the controller: it integrates its *own* model (the
exact arm, while the controller may use a perturbed one) with a finer integrator, and returns
measurements corrupted by additive white Gaussian noise.

Noise convention (the report says "variance 1e-3"): ``noise_std`` is the standard deviation of
the noise added to every state component, default 1e-3.  An independent closed-loop reference
reproduces the report's figures only when 1e-3 is read as the standard deviation; with
``std = sqrt(1e-3)`` the error settles near 0.06.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.integrators import Integrator
from ..errors import InputError
from ..model.base import ArmModel, as_count, as_float_array, as_scalar, as_vector
from .plant_disturbances import DampedDynamics, coulomb_velocity


@dataclass
class Plant:
    """A simulated arm.

    Parameters
    ----------
    model : ArmModel
        The plant's dynamics (the "true" arm).
    x0 : array (nx,)
        Initial state.
    dt : float
        How long each input of :meth:`step` is held [s]: the controller interval ``h``
        (a sample of ``m`` intervals passes ``m`` inputs to :meth:`step`).
    substeps : int
        RK4 steps per ``dt`` (``method="rk4"``).
    method : {"rk4", "adaptive"}
        Fixed-step RK4 or scipy's adaptive DOP853 (rtol 1e-10).
    noise_std : float
        Standard deviation of the measurement noise on each state component.
    seed : int or None
        Seed of the noise generator, an integer >= 0 (a fixed seed makes a run repeatable;
        None draws fresh entropy).
    viscous, coulomb : array (nv,) or None
        Joint viscous [Nm s/rad] and Coulomb [Nm] friction of the plant only (default none):
        viscous in the integrated ODE, Coulomb exact (with stiction) by an implicit impulse in
        each RK4 substep (:mod:`arm_sqp.mpc.plant_disturbances`; ``method="rk4"`` only).
    """

    model: ArmModel
    x0: np.ndarray
    dt: float = 0.1
    substeps: int = 10
    method: str = "rk4"
    noise_std: float = 0.0
    seed: int | None = 0
    viscous: np.ndarray | None = None
    coulomb: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, ArmModel):
            raise InputError(f"plant model must be an ArmModel, got {self.model!r:.80}")
        self.x0 = as_vector(self.x0, self.model.nx, "plant x0")
        self.dt = as_scalar(self.dt, "plant input duration dt [s]")
        if not self.dt > 0:
            raise InputError(f"plant input duration dt must be positive [s], got {self.dt}")
        self.substeps = as_count(self.substeps, "plant substeps")
        self.noise_std = as_scalar(self.noise_std, "noise_std")
        if self.seed is not None:
            self.seed = as_count(self.seed, "noise seed", minimum=0)
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise InputError(f"noise_std must be a non-negative number, got {self.noise_std}")
        if self.method not in ("rk4", "adaptive"):
            raise InputError(f"plant method must be rk4 or adaptive, got {self.method!r}")
        self._integrator = Integrator("rk4", self.substeps)
        self._set_friction()
        self.reset()

    def _set_friction(self) -> None:
        nv = self.model.nv
        for key in ("viscous", "coulomb"):
            value = np.zeros(nv) if getattr(self, key) is None else getattr(self, key)
            value = as_vector(value, nv, f"plant {key} friction")
            if np.any(value < 0):
                raise InputError(f"plant {key} friction must be >= 0, got {value.tolist()}")
            setattr(self, key, value)
        if np.any(self.coulomb > 0) and self.method != "rk4":
            raise InputError(
                "Coulomb friction is set-valued (stiction), which the adaptive ODE solver "
                "cannot integrate: use plant method rk4"
            )
        self._dynamics = DampedDynamics(self.model, self.viscous) if self.viscous.any() else None

    @property
    def rigid_body_model(self) -> ArmModel:
        """The arm the plant simulates, with its payload (its joint friction aside): what the
        true model error of an estimator is measured against."""
        return self.model

    def reset(self) -> None:
        """Back to ``x0`` with the noise generator re-seeded."""
        self.x = self.x0.copy()
        self.last_path = self.x[None].copy()
        self.rng = np.random.default_rng(self.seed)

    def measure(self) -> np.ndarray:
        """The current state plus noise."""
        if self.noise_std == 0.0:
            return self.x.copy()
        return self.x + self.noise_std * self.rng.standard_normal(self.x.shape)

    def step(self, u: np.ndarray, durations: np.ndarray | None = None) -> np.ndarray:
        """Apply the inputs ``u`` in turn, each held for ``dt``; returns the new (true) state.

        The state after each input is kept in :attr:`last_path` ``(m, nx)``.

        Parameters
        ----------
        u : array (nu,) or (m, nu)
            One input [Nm], or ``m`` inputs applied one after the other (one sample of ``m``
            controller intervals).
        durations : array (m,), optional
            How long each input is held [s] (default ``dt`` each; a computation delay cuts a
            sample into other pieces).  RK4 takes ``ceil(substeps * duration / dt)`` equal
            steps per piece.

        Raises InputError for a wrong shape or a non-finite input (a NaN torque would make
        the plant's state NaN silently).
        """
        m = self.model
        U = as_float_array(u, "plant input u [Nm]")
        if U.ndim == 1:
            U = U[None]
        if U.ndim != 2 or U.shape[1] != m.nu or U.shape[0] < 1:
            raise InputError(
                f"plant input u [Nm] must have shape ({m.nu},) or (m, {m.nu}), got {U.shape}"
            )
        if not np.all(np.isfinite(U)):
            raise InputError(f"plant input u [Nm] must be finite, got {U.tolist()}")
        if durations is not None:
            durations = as_float_array(durations, "plant input durations [s]").reshape(-1)
            if durations.shape != (U.shape[0],) or not np.all(durations > 0):
                raise InputError(
                    f"plant input durations [s] must be {U.shape[0]} positive times, got "
                    f"{durations.tolist()}"
                )
        path = np.empty((U.shape[0], m.nx))
        for i, ui in enumerate(U):
            self.x = self._advance(ui[None], None if durations is None else float(durations[i]))
            path[i] = self.x
        self.last_path = path
        return self.x.copy()

    def _advance(self, u: np.ndarray, dt: float | None = None) -> np.ndarray:
        m = self.model if self._dynamics is None else self._dynamics
        dt = self.dt if dt is None else dt
        if self.method == "rk4":
            steps = (
                self.substeps
                if dt == self.dt
                else max(1, int(np.ceil(self.substeps * dt / self.dt - 1e-9)))
            )
            if self.coulomb.any():
                return self._advance_coulomb(m, u, dt, steps)
            integrator = self._integrator if steps == self.substeps else Integrator("rk4", steps)
            return integrator._step(m, self.x[None], u, np.array([dt]))[0]
        from scipy.integrate import solve_ivp

        sol = solve_ivp(
            lambda _t, x: m._f(x[None], u)[0],
            (0.0, dt),
            self.x,
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
        )
        return sol.y[:, -1]

    def _advance_coulomb(self, m, u: np.ndarray, duration: float, steps: int) -> np.ndarray:
        # per substep: predictor, the implicit dry-friction impulse, corrector with it as a
        # constant torque; a sticking joint ends at rest, having slowed down evenly from its
        # velocity at the start of the substep (none: it stays put) (plant_disturbances)
        nq, dt = self.model.nq, duration / steps
        one, x, h = Integrator("rk4", 1), self.x[None], np.array([dt])
        for _ in range(steps):
            predicted = one._step(m, x, u, h)[0]
            q, v = predicted[:nq], predicted[nq:]
            w, z = coulomb_velocity(self.model.mass_matrix(q), v, dt * self.coulomb)
            corrected = one._step(m, x, u - z / dt, h)[0]
            stuck = (w == 0.0) & (self.coulomb > 0)
            corrected[:nq][stuck] = (x[0, :nq] + 0.5 * dt * x[0, nq:])[stuck]
            corrected[nq:][stuck] = 0.0
            x = corrected[None]
        return x[0]
