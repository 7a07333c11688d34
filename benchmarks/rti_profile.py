"""The compiled RTI path against the interpreted one, and where one RTI step's time goes.

Used by ``bench_rti.py`` (same run as its IPOPT rows).  Two paths of the same controller:

* ``compiled`` -- the defaults: the stage-wise QP path (compiled Riccati recursion of
  :mod:`arm_sqp.qp.riccati`, the RTI preparation in one compiled call) and the model's default
  dynamics;
* ``interpreted`` -- the general path as it was before issue 10: band-LU polish
  (``qp_settings={"stage_path": False}``) and the model evaluated by Pinocchio from Python.

:func:`profile_step` times the pieces of one RTI step on the compiled path at a plan from the
nominal loop: linearise (the batched sensitivity call), factorise (the one compiled call that
writes the dynamics rows and factorises), solve (the prepared back-substitution), and what the
Python glue adds around them in ``prepare()`` and ``feedback()``.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from arm_sqp.mpc.closed_loop import ClosedLoopConfig, controller_ocp, run_closed_loop
from arm_sqp.mpc.rti import RTIController, RTIOptions
from arm_sqp.ocp import OCP

PATHS = ("compiled", "interpreted")


def path_options(path: str) -> tuple[RTIOptions, dict]:
    """``(RTIOptions, OCP overrides)`` of a path."""
    dyn = {"dynamics": "interpreted"} if "dynamics" in OCP.__dataclass_fields__ else {}
    if path == "compiled":
        return RTIOptions(), {}
    return RTIOptions(qp_settings={"stage_path": False}), dyn


def run_path(config: ClosedLoopConfig, model, path: str) -> dict:
    """One closed loop on ``path``: medians [ms] of the RTI step and of the feedback."""
    rti, overrides = path_options(path)
    res = run_closed_loop(replace(config, rti=rti), model, ocp_overrides=overrides)
    step = 1e3 * (res.prepare_s + res.feedback_s)
    return {
        "samples": res.samples_run,
        "converged": res.converged,
        "step_ms": float(np.median(step)),
        "step_p99_ms": float(np.percentile(step, 99)),
        "feedback_ms": float(np.median(1e3 * res.feedback_s)),
        "fallbacks": int(sum(1 for f in res.fallback if f)),
        "U": res.U,
    }


def _median_us(fn, repeats: int, setup=None) -> float:
    times = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times))


def profile_step(config: ClosedLoopConfig, model, repeats: int = 400) -> dict[str, float]:
    """Median [us] of each piece of one RTI step on the compiled path (see module doc), at
    the plan of sample 20; ``active-set steps`` is how many solves its feedback needed (1:
    the predicted active set was right)."""
    ocp = controller_ocp(config, model)
    ctrl = RTIController(ocp, RTIOptions(), sample_time=config.sample_time)
    ctrl.initialize(ocp.x0)
    x = ocp.x0
    for _ in range(20):  # a plan from mid-loop (the prediction stands in for the plant)
        ctrl.feedback(x)
        x = ctrl.plan[0][ctrl.m]
        ctrl.shift()
        ctrl.prepare()
    sub, ms = ctrl.subproblem, ctrl.ms
    backend = sub.backend
    z, y_box = ctrl.z.copy(), ctrl.y_box.copy()
    X, U, h = z[ms.ix[:-1]], z[ms.iu], ms.interval_lengths(z)
    N, nx, nu = ms.N, ms.nx, ms.nu
    out = (np.empty((N, nx)), np.empty((N, nx, nx)), np.empty((N, nx, nu)), np.empty((N, nx)))
    kernel = getattr(ms, "kernel", None)
    if kernel is not None:
        linearise = lambda: kernel.sensitivities(X, U, h, out=out)  # noqa: E731
    else:
        linearise = lambda: ms.integrator._step_sens(ms.model, X, U, h)  # noqa: E731
    res = {"linearise": _median_us(linearise, repeats)}
    F, Fx, Fu = (a.copy() for a in (linearise() if kernel is None else out)[:3])
    zc, yc = np.ascontiguousarray(z), np.ascontiguousarray(y_box)
    factorise = lambda: backend.prepare_dynamics(zc, F, Fx, Fu, sub.D, yc)  # noqa: E731
    res["factorise"] = _median_us(factorise, repeats)
    res["solve"] = _median_us(backend.solve_prepared, repeats, setup=factorise)
    factorise()
    res["active-set steps"] = backend.solve_prepared().info["active_set_steps"]

    def restore():
        ctrl.z, ctrl.y_box = z.copy(), y_box.copy()
        ctrl.prepare()

    prepare = _median_us(ctrl.prepare, repeats, setup=lambda: setattr(ctrl, "z", z.copy()))
    feedback = _median_us(lambda: ctrl.feedback(x), repeats, setup=restore)
    res["prepare"], res["feedback"] = prepare, feedback
    res["prepare glue"] = prepare - res["linearise"] - res["factorise"]
    res["feedback glue"] = feedback - res["solve"]
    res["step"] = prepare + feedback
    return res
