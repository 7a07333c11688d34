"""Discretised dynamics: integrators with sensitivities, step kernels (interpreted or compiled
C generated through CasADi), and the C compiler cache.

The compiled path (``compiled``, ``symbolic``, ``c_step``) is imported only when used: it
needs CasADi.
"""

from .integrators import INTEGRATOR_LABELS, INTEGRATORS, Integrator, get_integrator
from .kernels import DYNAMICS, StepKernel, make_step_kernel

__all__ = [
    "DYNAMICS",
    "INTEGRATORS",
    "INTEGRATOR_LABELS",
    "Integrator",
    "StepKernel",
    "get_integrator",
    "make_step_kernel",
]
