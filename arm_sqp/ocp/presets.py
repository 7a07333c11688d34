"""The report's four optimal control problems as presets of :class:`OCP`, and its start
and goal states."""

from __future__ import annotations

from ..errors import InputError
from ..model.base import ArmModel
from .problem import OCP, REPORT_GOAL, REPORT_X0

OCP_NAMES = ("terminal-constraint", "terminal-penalty", "min-time", "energy-time")
"""Names of the report's problems (12), (16), (20), (22)."""


def _model_or_default(model: ArmModel | None) -> ArmModel:
    if model is not None:
        return model
    from ..model.arm import Arm

    return Arm.from_urdf()


REPORT_PROBLEMS: dict[str, dict] = {
    # (12): quadratic cost, x_N = x_g, t_f = 3 s
    "terminal-constraint": dict(
        N=60, h=0.05, Q=10.0, R=0.1, P=0.0, terminal_constraint=True, u_ref="gravity"
    ),
    # (16): (12) with the terminal constraint replaced by P = 1e8 I
    "terminal-penalty": dict(
        N=60, h=0.05, Q=10.0, R=0.1, P=1e8, terminal_constraint=False, u_ref="gravity"
    ),
    # (20): minimise t_f, x_N = x_g, Heun, N = 100
    "min-time": dict(
        N=100, integrator="heun", free_time=True, Q=0.0, R=0.0, P=0.0, w_T=1.0,
        terminal_constraint=True,
    ),
    # (22): sum u'Ru + w_T t_f with R = I, w_T = 1e6, x_N = x_g, Heun, N = 100
    "energy-time": dict(
        N=100, integrator="heun", free_time=True, Q=0.0, R=1.0, P=0.0, w_T=1e6,
        terminal_constraint=True,
    ),
}  # fmt: skip
"""The report's settings of each problem (fields of :class:`OCP`); see :data:`OCP_NAMES`."""


def make_ocp(problem: str, model: ArmModel | None = None, /, **kw) -> OCP:
    """One of the report's problems (see :data:`OCP_NAMES`), with overrides ``kw``.

    ``model`` defaults to the packaged two-link arm through Pinocchio; the OCP's ``name`` is
    the problem's unless ``kw`` gives another.
    """
    try:
        opts = dict(REPORT_PROBLEMS[problem])
    except KeyError:
        known = ", ".join(OCP_NAMES)
        raise InputError(f"unknown OCP {problem!r}; choose one of {known}") from None
    opts["name"] = problem
    opts.update(kw)
    return OCP(_model_or_default(model), **opts)


def terminal_constraint_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (12): quadratic cost, ``x_N = x_g``, t_f = 3 s, h = 0.05 s, Q = 10, R = 0.1."""
    return make_ocp("terminal-constraint", model, **kw)


def terminal_penalty_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (16): OCP (12) with the terminal constraint replaced by P = 1e8 I."""
    return make_ocp("terminal-penalty", model, **kw)


def min_time_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (20): minimise t_f, ``x_N = x_g``, Heun, N = 100."""
    return make_ocp("min-time", model, **kw)


def energy_time_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (22): ``sum u'Ru + w_T t_f`` with R = I, w_T = 1e6, ``x_N = x_g``, N = 100."""
    return make_ocp("energy-time", model, **kw)


__all__ = [
    "OCP",
    "OCP_NAMES",
    "REPORT_GOAL",
    "REPORT_PROBLEMS",
    "REPORT_X0",
    "energy_time_ocp",
    "make_ocp",
    "min_time_ocp",
    "terminal_constraint_ocp",
    "terminal_penalty_ocp",
]
