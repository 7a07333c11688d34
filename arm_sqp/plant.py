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

from .errors import InputError
from .integrators import Integrator
from .model import ArmModel, as_count, as_scalar, as_vector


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
        Sampling time [s] (input held constant over a sample).
    substeps : int
        RK4 steps per sample (``method="rk4"``).
    method : {"rk4", "adaptive"}
        Fixed-step RK4 or scipy's adaptive DOP853 (rtol 1e-10).
    noise_std : float
        Standard deviation of the measurement noise on each state component.
    seed : int or None
        Seed of the noise generator, an integer >= 0 (a fixed seed makes a run repeatable;
        None draws fresh entropy).
    """

    model: ArmModel
    x0: np.ndarray
    dt: float = 0.1
    substeps: int = 10
    method: str = "rk4"
    noise_std: float = 0.0
    seed: int | None = 0

    def __post_init__(self) -> None:
        if not isinstance(self.model, ArmModel):
            raise InputError(f"plant model must be an ArmModel, got {self.model!r:.80}")
        self.x0 = as_vector(self.x0, self.model.nx, "plant x0")
        self.dt = as_scalar(self.dt, "plant sampling time dt [s]")
        if not self.dt > 0:
            raise InputError(f"sampling time must be positive, got {self.dt}")
        self.substeps = as_count(self.substeps, "plant substeps")
        self.noise_std = as_scalar(self.noise_std, "noise_std")
        if self.seed is not None:
            self.seed = as_count(self.seed, "noise seed", minimum=0)
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise InputError(f"noise_std must be a non-negative number, got {self.noise_std}")
        if self.method not in ("rk4", "adaptive"):
            raise InputError(f"plant method must be rk4 or adaptive, got {self.method!r}")
        self._integrator = Integrator("rk4", self.substeps)
        self.reset()

    def reset(self) -> None:
        """Back to ``x0`` with the noise generator re-seeded."""
        self.x = self.x0.copy()
        self.rng = np.random.default_rng(self.seed)

    def measure(self) -> np.ndarray:
        """The current state plus noise."""
        if self.noise_std == 0.0:
            return self.x.copy()
        return self.x + self.noise_std * self.rng.standard_normal(self.x.shape)

    def step(self, u: np.ndarray) -> np.ndarray:
        """Apply ``u`` (shape (nu,), finite [Nm]) for one sample; returns the new true state.

        Raises InputError for a wrong shape or a non-finite input (a NaN torque would make
        the plant's state NaN silently).
        """
        m = self.model
        u = as_vector(u, m.nu, "plant input u [Nm]").reshape(1, m.nu)
        if self.method == "rk4":
            self.x = self._integrator._step(m, self.x[None], u, np.array([self.dt]))[0]
        else:
            from scipy.integrate import solve_ivp

            sol = solve_ivp(
                lambda _t, x: m._f(x[None], u)[0],
                (0.0, self.dt),
                self.x,
                method="DOP853",
                rtol=1e-10,
                atol=1e-12,
            )
            self.x = sol.y[:, -1]
        return self.x.copy()
