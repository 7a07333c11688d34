"""Text of closed-loop runs: the controller in one line, how a run ended, the JSON summary,
the text report of ``arm-sqp closed-loop`` and the rows of the demo's scenario table."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from .solve_options import model_description

if TYPE_CHECKING:
    from ..model.base import ArmModel
    from ..mpc.closed_loop import ClosedLoopConfig, ClosedLoopResult

SCENARIO_TEXT = {
    "nominal": "exact model, exact state",
    "mismatch": "controller model with the report's parametric error",
    "noise": "measurement noise",
    "mismatch+noise": "parametric error and measurement noise",
}
WARM_START = {"shift": "shifted plan", "none": "previous plan as is"}
QP_MODE_TEXT = {"polish": "", "backend": " solving every QP itself (no polish)"}
"""What :func:`describe_controller` adds for each ``qp_mode``."""
SCENARIO_HEADER = (
    "scenario",
    "status",
    "time to converge [s]",
    "final error (true)",
    "final error (measured)",
    "RTI median [ms]",
    "RTI p99 [ms]",
    "feedback median [ms]",
    "deadline misses",
)
"""Columns of :func:`scenario_row` (the demo's summary table)."""


def model_kind(model: ArmModel) -> str:
    """``"pinocchio"`` or ``"closed-form"``."""
    return "closed-form" if type(model).__name__ == "LagrangianArm" else "pinocchio"


EE_PROBLEM = "the end-effector OCP (ee_goal_ocp)"
"""How the controller's problem is named with ``--ee-goal``."""


def describe_controller(
    config: ClosedLoopConfig, model: ArmModel, problem: str = "OCP (16)"
) -> str:
    """One line: OCP, integrator, grid, QP and the controller model's error."""
    cfg, rti = config, config.rti
    its = "1 QP (RTI)" if rti.sqp_iterations == 1 else f"{rti.sqp_iterations} SQP iterations"
    if cfg.m == 1:
        applied = "first input"
    elif cfg.apply == "plan":
        applied = f"first {cfg.m} inputs, {cfg.h:g} s each"
    else:
        applied = f"first input held for {cfg.sample_time:g} s"
    text = (
        f"{problem}, RK4 x {cfg.substeps}, N = {cfg.N}, h = {cfg.h:g} s "
        f"({cfg.N * cfg.h:g} s horizon), sample {cfg.sample_time:g} s ({applied}); {its} per "
        f"sample, QP {rti.qp_solver}{QP_MODE_TEXT[rti.qp_mode]}, warm start "
        f"{WARM_START[rti.shift]}"
    )
    if cfg.has_mismatch:
        if model_kind(model) == "closed-form":
            error = ", ".join(f"{k} = {v:g}" for k, v in cfg.mismatch.items())
        else:
            error = f"masses, inertias and armature x{cfg.mismatch_scale:g}"
        text += f"; model error: {error}"
    return text


def closed_loop_summary(res: ClosedLoopResult, model: ArmModel) -> dict:
    """``res.summary()`` plus the settings that produced it (the JSON of ``closed-loop``)."""
    cfg = res.config
    out = dict(res.summary())
    out.update(
        model=model_kind(model),
        arm=model.name,
        N=cfg.N,
        h=cfg.h,
        sample_time=cfg.sample_time,
        apply=cfg.apply,
        substeps=cfg.substeps,
        tol=cfg.tol,
        qp_solver=cfg.rti.qp_solver,
        qp_mode=cfg.rti.qp_mode,
        sqp_iterations=cfg.rti.sqp_iterations,
        shift=cfg.rti.shift,
        x0=np.asarray(cfg.x0, float),
        x_goal=np.asarray(cfg.x_goal, float),
        x_final=res.X[-1],
        goal_error=cfg.goal_error,
        plant={**dataclasses.asdict(cfg.plant), "urdf_dynamics": cfg.plant.with_urdf_dynamics},
    )
    if cfg.estimator.active:
        from ..mpc.offset_free import estimator_summary

        out["estimator"] = estimator_summary(res)
    return out


def scenario_row(res: ClosedLoopResult) -> list[str]:
    """Row of :data:`SCENARIO_HEADER` for one run."""
    s = res.summary()

    def ms(value) -> str:
        return "-" if value is None else f"{value:.2f}"

    t_conv = s["convergence_time_s"]
    return [
        res.config.scenario,
        s["status"],
        "-" if t_conv is None else f"{t_conv:.1f}",
        f"{s['final_error']:.2e}",
        f"{s['final_measured_error']:.2e}",
        ms(s["rti_ms"]["median"]),
        ms(s["rti_ms"]["p99"]),
        ms(s["feedback_ms"]["median"]),
        str(s["deadline_misses"]),
    ]


def status_text(res: ClosedLoopResult) -> str:
    """One line saying how the loop ended (used by the text report and the demo)."""
    cfg, n = res.config, res.samples_run
    if res.status == "converged":
        rule = (
            f", then stayed within {cfg.tol:g} for {cfg.stay_time:g} s"
            if cfg.converge == "stay"
            else ""
        )
        return (
            f"converged at {res.convergence_time_s:.1f} s ({cfg.stop_on} error below "
            f"{cfg.tol:g}{rule}; {n} samples run)"
        )
    if res.status == "initial_solve_failed":
        why = f" ({res.init_message})" if res.init_message else ""
        return (
            f"stopped before the first sample: the initial solve ended '{res.init_status}'"
            f"{why}, so there is no plan to apply"
        )
    if res.status == "controller_failed":
        return (
            f"stopped after {n} samples: {cfg.max_fallbacks} samples in a row fell back to the "
            "previous plan (no usable QP solution)"
        )
    text = f"not converged in {n} samples"
    errors = res.errors if cfg.stop_on == "true" else res.measured_errors
    below = np.flatnonzero(errors < cfg.tol)
    if cfg.converge == "stay" and below.size:
        text += (
            f" (the {cfg.stop_on} error was below {cfg.tol:g} first at "
            f"{below[0] * cfg.sample_time:.1f} s, but never for {cfg.stay_time:g} s)"
        )
    return text


STEADY_CHANGE = 0.1
"""An off-target loop counts as settled (a steady offset) when its state changed by less than
this fraction of ``tol`` over the last sample."""


def offset_text(res: ClosedLoopResult, model: ArmModel, short: bool = False) -> str:
    """Where an off-target loop ended (:attr:`ClosedLoopResult.off_target`): each joint's
    position offset ``q - q_goal`` and whether the state still moved.  ``short``: only the
    largest offset (the one-line stderr message)."""
    from ..trajectories import joint_units

    cfg, off = res.config, res.final_offset
    nq = off.size // 2
    names = list(res.joint_names) or list(model.joint_names)
    units = [u[0] for u in joint_units(model, nq)]
    worst = int(np.argmax(np.abs(off[:nq])))
    if short:
        return (
            f"off target by q - q_goal = {off[worst]:+.3g} {units[worst]} at {names[worst]} "
            f"(largest of {nq} joints)"
        )
    joints = ", ".join(f"{n} {v:+.3g} {u}" for n, v, u in zip(names, off[:nq], units, strict=True))
    change = res.last_sample_change
    if res.samples_run and change < STEADY_CHANGE * cfg.tol:
        motion = f"steady: the state changed by {change:.1e} over the last sample"
    elif res.samples_run:
        motion = f"still moving: the state changed by {change:.1e} over the last sample"
    else:
        motion = "no sample ran"
    return (
        f"true error {res.final_error:.3e} >= tol {cfg.tol:g} at the end; q - q_goal: "
        f"{joints}; largest |dq| {np.max(np.abs(off[nq:])):.3g}; {motion}"
    )


def text_report(
    res: ClosedLoopResult,
    model: ArmModel,
    summary: dict,
    problem: str = "OCP (16)",
    extra: list[tuple[str, str]] | None = None,
) -> str:
    """The table ``arm-sqp closed-loop`` prints: settings, outcome, errors, timings, and the
    ``extra`` rows (a task's end-effector error and distances)."""
    cfg = res.config

    def ms(stats: dict) -> str:
        if stats["median"] is None:
            return "-"
        return f"median {stats['median']:.2f}, p99 {stats['p99']:.2f}, max {stats['max']:.2f} ms"

    noise = f", noise std {cfg.noise_std:g}, seed {cfg.seed}" if cfg.has_noise else ""
    first = summary["first_below_tol_s"]
    qp = summary["qp_backend_iterations"]
    init = summary["initial_solve"]

    def when(t) -> str:
        return "never" if t is None else f"{t:.1f} s"

    with np.printoptions(precision=6, suppress=True, linewidth=100):
        rows = [
            ("scenario", f"{cfg.scenario} ({SCENARIO_TEXT[cfg.scenario]}{noise})"),
            ("plant", f"{model_description(model)}; {cfg.plant.describe()}"),
            ("controller", describe_controller(cfg, model, problem)),
            ("dynamics", res.dynamics),
            ("status", status_text(res)),
            (
                "final error",
                f"true {res.final_error:.3e}, measured {res.final_measured_error:.3e} "
                f"(tol {cfg.tol:g})",
            ),
            ("first below tol", f"true {when(first['true'])}, measured {when(first['measured'])}"),
            ("x0", str(np.asarray(cfg.x0))),
            ("x_final", str(res.X[-1])),
            ("goal", str(res.x_goal)),
            *([("off target", offset_text(res, model))] if res.off_target else []),
            *_estimator_rows(summary.get("estimator")),
            *(extra or []),
        ]
    if res.samples_run:
        rows += [
            ("RTI step", ms(summary["rti_ms"])),
            ("  preparation", ms(summary["prepare_ms"])),
            ("  feedback", ms(summary["feedback_ms"])),
            (
                "deadline misses",
                f"{summary['deadline_misses']} of {res.samples_run} samples took longer than "
                f"the {cfg.sample_time:g} s sample",
            ),
            (
                "QP (ADMM) iterations",
                f"median {qp['median']:g}, max {qp['max']} per sample; "
                f"{qp['back_substitution_only_samples']} of {res.samples_run} samples needed "
                "none (one back-substitution on the predicted active set)",
            ),
            ("input bounds", f"max violation {summary['max_input_violation']:.3g}"),
            ("fallbacks", f"{summary['fallback_samples']} samples"),
        ]
    rows.append(
        ("initial solve", f"{init['status']} after {init['sqp_iterations']} SQP iterations")
    )
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


def _estimator_rows(est: dict | None) -> list[tuple[str, str]]:
    """The estimator's rows of :func:`text_report` (none without one)."""
    if not est:
        return []
    delay = est["delay_s"]
    delay = f", delay {delay}" + ("" if delay == "measured" else " s") if delay else ""
    rows = [("estimator", f"{est['kind']}, disturbance {est['disturbance']}, measure "
                          f"{est['measure']}{delay}")]  # fmt: skip
    if est["final_estimate_error"] is not None:
        rows.append(("estimate error", f"final |x_hat - x| {est['final_estimate_error']:.3e}"))
    if "final_disturbance" in est:
        d, m = np.asarray(est["final_disturbance"]), np.asarray(est["final_model_error"])
        rows.append(("disturbance", f"final d_hat {d} Nm, true model error {m} Nm"))
    return rows
