"""``RTIOptions.qp_mode="backend"`` (``closed-loop --qp-mode backend``): OSQP solves every QP of
the loop itself, warm-started, with no polish, and the report's loop ends as with the default
polish (which answers every QP without an ADMM iteration)."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.errors import InputError
from arm_sqp.mpc import ClosedLoopConfig, RTIOptions, build_controller, run_closed_loop
from arm_sqp.mpc.qp_mode import QP_MODES, backend_settings
from cli_helpers import last_json, run_main


@pytest.fixture(scope="module")
def arm():
    return Arm.from_urdf()


def run(arm, scenario: str, mode: str):
    """The loop and, per sample, the QP path and the backend's iterations."""
    seen = []
    cfg = ClosedLoopConfig(scenario=scenario, rti=RTIOptions(qp_mode=mode))
    res = run_closed_loop(cfg, arm, on_sample=lambda k, fb, x: seen.append(fb))
    return res, seen


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal", "mismatch"])
def test_backend_mode_iterates_osqp_and_ends_like_the_default(arm, scenario):
    default, fb_default = run(arm, scenario, "polish")
    backend, fb_backend = run(arm, scenario, "backend")
    assert backend.converged and default.converged
    # the same outcome: convergence time and samples (8.2 s nominal, 7.9 s mismatch)
    assert backend.convergence_time_s == default.convergence_time_s
    assert backend.samples_run == default.samples_run and backend.fallback_samples == 0
    assert abs(backend.final_error - default.final_error) < 1e-5
    # ADMM ran on every sample, and nothing else solved a QP
    assert np.all(backend.qp_iterations > 0) and len(fb_backend) == backend.samples_run
    assert {fb.qp_path for fb in fb_backend} == {"osqp"}
    assert all(fb.qp_status == "solved" for fb in fb_backend)
    # the default: the Riccati path, no ADMM iteration (what the issue measured)
    assert np.all(default.qp_iterations == 0)
    assert {fb.qp_path for fb in fb_default} <= {"riccati"}
    # the applied inputs differ by ADMM's accuracy, not by a different control
    du = np.abs(backend.U - default.U).max() / np.abs(default.U).max()
    assert du < 5e-3, du


def test_the_per_sample_backend_has_no_polish(arm):
    ctrl = build_controller(ClosedLoopConfig(rti=RTIOptions(qp_mode="backend")), arm)
    first = ctrl.initialize(ctrl.ocp.x0)
    assert first.status == "converged"
    be = ctrl.solver.backend  # the backend of the loop's QPs
    assert be.refine is False and not be.has_stage_path
    assert be.settings["polishing"] is False and be.fallback_solver == ""
    assert be.solver.settings.polishing == 0  # the OSQP object of the first solve, kept
    fb = ctrl.feedback(ctrl.ocp.x0)
    assert fb.qp_path == "osqp" and fb.qp_iterations > 0 and not fb.fallback
    assert be.solver.settings.polishing == 0
    again = ctrl.initialize(ctrl.ocp.x0)  # a new first solve: polished again, the same result
    assert again.objective == first.objective and again.iterations == first.iterations
    # the default controller: polished, the feedback one back-substitution
    ctrl = build_controller(ClosedLoopConfig(), arm)
    ctrl.initialize(ctrl.ocp.x0)
    assert ctrl.solver.backend.refine and ctrl.solver.backend.has_stage_path
    fb = ctrl.feedback(ctrl.ocp.x0)
    assert fb.qp_path == "riccati" and fb.qp_iterations == 0


def test_osqp_settings_change_on_a_live_backend():
    from arm_sqp.errors import SolverError
    from arm_sqp.qp import make_backend

    with pytest.raises(SolverError, match="cannot change its solver's settings"):
        make_backend("piqp").update_solver_settings(polishing=False)
    be = make_backend("osqp")
    be.update_solver_settings(polishing=False)  # before any OSQP object: kept for it
    assert be.settings["polishing"] is False


def test_settings_of_each_mode():
    assert backend_settings("polish", "osqp", {"eps_abs": 1e-7}, True) == {"eps_abs": 1e-7}
    first = backend_settings("backend", "osqp", {}, initial=True)
    loop = backend_settings("backend", "osqp", {}, initial=False)
    assert first == {"refine": False, "polishing": True, "fallback_solver": ""}
    assert loop == {"refine": False, "polishing": False, "fallback_solver": ""}
    assert backend_settings("backend", "piqp", {}, False) == {"refine": False}
    assert backend_settings("backend", "osqp", {"polishing": True}, False)["polishing"] is True
    with pytest.raises(InputError, match="qp_mode must be one of polish, backend, got 'admm'"):
        RTIOptions(qp_mode="admm")
    assert RTIOptions().qp_mode == "polish" == QP_MODES[0]


def test_cli_qp_mode(capsys):
    base = ["closed-loop", "--model", "closed-form", "--json"]
    code, out, err = run_main(capsys, *base, "--qp-mode", "backend")
    s = last_json(out)
    assert code == 0, err
    assert s["qp_mode"] == "backend" and s["status"] == "converged"
    qp = s["qp_backend_iterations"]
    assert qp["median"] > 0 and qp["back_substitution_only_samples"] == 0
    code, out, err = run_main(capsys, *base)
    d = last_json(out)
    assert code == 0 and d["qp_mode"] == "polish"
    assert d["qp_backend_iterations"]["max"] == 0
    assert d["convergence_time_s"] == s["convergence_time_s"]
    code, out, err = run_main(capsys, "closed-loop", "--qp-mode", "plain")
    assert code == 2 and "--qp-mode: invalid choice: 'plain'" in err
    code, out, _ = run_main(capsys, "closed-loop", "--model", "closed-form", "--qp-mode",
                            "backend", "--max-samples", "2")  # fmt: skip
    assert "QP osqp solving every QP itself (no polish)" in out
