"""The compiled model path: generated C against Pinocchio, finite differences, the cache, the
fallback without a compiler, and the SQP / closed loop through both paths.

Cache tests run in subprocesses with their own ``ARM_SQP_CACHE``: a process keeps the libraries
it loaded, and overwriting a loaded library in place would crash it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.dynamics import compiled, kernels
from arm_sqp.dynamics.compiled import CompiledKernel, CompiledPathError, check_states
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import FallbackWarning, InterpretedKernel, make_step_kernel
from arm_sqp.errors import InputError
from arm_sqp.model.arm import PACKAGED_URDF
from arm_sqp.model.robots import load_robot, robot_urdf
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.ocp import make_ocp
from arm_sqp.sqp import SQPSolver
from compiler_check import needs_cc
from fd import central_difference

ROOT = Path(__file__).resolve().parent.parent


def user_arm() -> Arm:
    """A user's URDF with armature and a joint locked away from zero."""
    return Arm.from_urdf(
        robot_urdf("ur5"),
        locked_joints=["wrist_2_joint"],
        reference_configuration={"wrist_2_joint": 0.7},
        armature=[0.3, 0.2, 0.1, 0.05, 0.02],
        end_effector="tool0",
    )


ARMS = {
    "two-link": Arm.from_urdf,
    "ur5": lambda: load_robot("ur5"),
    "panda": lambda: load_robot("panda"),  # fingers locked
    "z1": lambda: load_robot("z1"),  # gripper locked
    "user-urdf": user_arm,
}


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@needs_cc
@pytest.mark.parametrize("name", list(ARMS))
def test_compiled_matches_pinocchio(name):
    arm = ARMS[name]()
    integ = Integrator("rk4", 2)
    kernel = make_step_kernel(arm, integ)
    assert isinstance(kernel, CompiledKernel) and kernel.path == "compiled", kernel.note
    ref = InterpretedKernel(arm, integ)  # Pinocchio's aba / computeABADerivatives
    X, U, h = check_states(arm, 20, np.random.default_rng(3))
    got, want = kernel.sensitivities(X, U, h), ref.sensitivities(X, U, h)
    for a, b, what in zip(got, want, ("F", "Fx", "Fu", "Fh"), strict=True):
        assert rel_err(a, b) < 1e-12, (name, what, rel_err(a, b))
    assert rel_err(kernel.step(X, U, h), want[0]) < 1e-12


@needs_cc
def test_euler_step_is_the_model_itself():
    """One Euler step is x + h f(x, u): the model's Jacobians against Pinocchio directly."""
    arm = load_robot("panda")
    kernel = make_step_kernel(arm, Integrator("euler", 1))
    X, U, _ = check_states(arm, 5, np.random.default_rng(4))
    h = np.full(5, 1e-3)
    F, Fx, Fu, Fh = kernel.sensitivities(X, U, h)
    f, A, B = arm.dynamics_jacobians(X, U)
    assert rel_err(Fh, f) < 1e-12
    assert rel_err((Fx - np.eye(arm.nx)) / 1e-3, A) < 1e-10
    assert rel_err(Fu / 1e-3, B) < 1e-10


@needs_cc
@pytest.mark.parametrize(("name", "substeps"), [("rk4", 2), ("heun", 1), ("euler", 3)])
def test_sensitivities_match_finite_differences(name, substeps):
    arm = Arm.from_urdf()
    kernel = make_step_kernel(arm, Integrator(name, substeps))
    rng = np.random.default_rng(5)
    x, u, h = rng.uniform(-1, 1, 4), rng.uniform(-50, 50, 2), 0.05
    _, Fx, Fu, Fh = (a[0] for a in kernel.sensitivities(x[None], u[None], h))

    def step(x_, u_, h_):
        return kernel.step(x_[None], u_[None], np.array([h_]))[0]

    assert np.allclose(Fx, central_difference(lambda z: step(z, u, h), x), atol=1e-6)
    assert np.allclose(Fu, central_difference(lambda z: step(x, z, h), u, 1e-4), atol=1e-7)
    assert np.allclose(Fh, central_difference(lambda z: step(x, u, z[0]), [h], 1e-7)[:, 0],
                       rtol=1e-6, atol=1e-6)  # fmt: skip


@needs_cc
def test_out_arrays_and_repeated_calls():
    arm = Arm.from_urdf()
    kernel = make_step_kernel(arm, Integrator("rk4", 1))
    X, U, h = check_states(arm, 6, np.random.default_rng(6))
    first = [a.copy() for a in kernel.sensitivities(X, U, h)]
    out = tuple(np.empty_like(a) for a in first)
    got = kernel.sensitivities(X, U, h, out=out)
    assert all(g is o for g, o in zip(got, out, strict=True))
    for a, b in zip(first, got, strict=True):
        assert np.array_equal(a, b)  # the same numbers on every call
    with pytest.raises(InputError, match="X \\(n, 4\\)"):
        kernel.sensitivities(X[:, :3], U, h)
    with pytest.raises(InputError, match="out arrays"):
        kernel.sensitivities(X, U, h, out=(out[0], out[1], out[1], out[3]))


@needs_cc
def test_reused_buffers_see_new_values():
    """The cached addresses of a caller's reused arrays: new values in them give the new
    results (as fresh arrays would), and a new array is checked again."""
    arm = Arm.from_urdf()
    kernel = make_step_kernel(arm, Integrator("rk4", 2))
    X, U, h = check_states(arm, 5, np.random.default_rng(8))
    X2, U2, _ = check_states(arm, 5, np.random.default_rng(9))
    out = (np.empty((5, 4)), np.empty((5, 4, 4)), np.empty((5, 4, 2)), np.empty((5, 4)))
    F = np.empty((5, 4))
    Xb, Ub = X.copy(), U.copy()
    for _ in range(2):  # the second call takes the cached path
        kernel.sensitivities(Xb, Ub, h, out=out)
        kernel.step(Xb, Ub, h, out=F)
    Xb[:], Ub[:] = X2, U2
    got = kernel.sensitivities(Xb, Ub, h, out=out)
    for a, b in zip(got, kernel.sensitivities(X2, U2, h), strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(kernel.step(Xb, Ub, h, out=F), kernel.step(X2, U2, h))
    with pytest.raises(InputError, match="out arrays"):
        kernel.sensitivities(Xb, Ub, h, out=(out[0], out[1], out[1], out[3]))


@needs_cc
@pytest.mark.parametrize("name", ["two-link", "panda"])
def test_rollout_matches_the_interpreted_simulation(name):
    arm = ARMS[name]()
    integ = Integrator("rk4", 2)
    kernel = make_step_kernel(arm, integ)
    assert isinstance(kernel, CompiledKernel)
    X, U, h = check_states(arm, 8, np.random.default_rng(3))
    U = 0.1 * U  # a gentle rollout of eight steps from X[0]
    ref = integ.simulate(arm, X[0], U, h)
    got = kernel.rollout(X[0], U, h)
    assert got.shape == (9, arm.nx)
    assert rel_err(got, ref) < 1e-12
    assert np.array_equal(InterpretedKernel(arm, integ).rollout(X[0], U, h), ref)
    with pytest.raises(InputError, match="x0"):
        kernel.rollout(X[0, :3], U, h)
    with pytest.raises(InputError, match="U"):
        kernel.rollout(X[0], U[:, :1], h)


@pytest.mark.parametrize("name", ["two-link", "panda", "user-urdf"])
def test_inverse_dynamics_is_b_a_plus_c_v_plus_g(name):
    """Arm's one-call RNEA against its own B, C and G terms (Pinocchio's crba, Coriolis
    matrix and gravity) and against the forward dynamics it inverts."""
    arm = ARMS[name]()
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, arm.nq)
        v, a = rng.normal(size=arm.nq), rng.normal(size=arm.nq)
        tau = arm.inverse_dynamics(q, v, a)
        ref = arm.mass_matrix(q) @ a + arm.coriolis_matrix(q, v) @ v + arm.gravity(q)
        assert rel_err(tau, ref) < 1e-12
        assert rel_err(arm.forward_dynamics(q, v, tau), a) < 1e-9
    with pytest.raises(InputError, match="a"):
        arm.inverse_dynamics(q, v, a[:1])


@needs_cc
def test_check_refuses_a_kernel_that_disagrees_with_pinocchio():
    arm = Arm.from_urdf()
    integ = Integrator("rk4", 1)
    kernel = compiled.compiled_kernel(arm, integ)
    other = Arm.from_urdf(armature=[90.0, 99.0])  # a different model
    with pytest.raises(CompiledPathError, match="differs from Pinocchio by"):
        compiled.verify(kernel, other, integ)
    assert compiled.verify(kernel, arm, integ) < 1e-12


def test_no_compiler_falls_back_and_says_why_once(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("ARM_SQP_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(kernels, "_WARNED", set())
    arm = Arm.from_urdf()
    with pytest.warns(FallbackWarning, match="'/nonexistent/cc' not found"):
        ocp = make_ocp("terminal-penalty", arm, N=20, h=0.15)
        res = SQPSolver(ocp).solve()
    assert res.converged
    assert res.dynamics.startswith("pinocchio (") and "not found" in res.dynamics
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once: the second kernel is quiet
        again = make_step_kernel(arm, Integrator("rk4", 1))
    assert again.path == "pinocchio" and "not found" in again.note


def test_no_compiler_cli_prints_one_line_and_reports_the_path(tmp_path):
    env = dict(os.environ, CC="/nonexistent/cc", ARM_SQP_CACHE=str(tmp_path))
    env["PYTHONPATH"] = str(ROOT)
    env.pop("PYTHONWARNINGS", None)  # conftest silences the note without a compiler
    cmd = [
        sys.executable,
        "-m",
        "arm_sqp.cli",
        "solve",
        "--ocp",
        "terminal-penalty",
        "--N",
        "20",
        "--dt",
        "0.15",
        "--json",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "compiled dynamics" in ln]
    assert len(lines) == 1 and lines[0].startswith("arm-sqp: warning: compiled dynamics")
    assert "Traceback" not in proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["status"] == "converged" and summary["dynamics"].startswith("pinocchio (")


def test_closed_form_and_interpreted_choices():
    from arm_sqp import LagrangianArm

    k = make_step_kernel(LagrangianArm.exact(), Integrator("rk4", 1))
    assert k.path == "closed-form" and "no compiled path" in k.note
    assert make_step_kernel(Arm.from_urdf(), Integrator(), "interpreted").path == "pinocchio"
    with pytest.raises(InputError, match="unknown dynamics 'fast'"):
        make_ocp("terminal-penalty", Arm.from_urdf(), dynamics="fast")


# -- the SQP and the closed loop through both paths -------------------------------------------
@needs_cc
def test_sqp_same_iterates_on_both_paths():
    arm = Arm.from_urdf()
    runs = {}
    for dyn in ("compiled", "interpreted"):
        ocp = make_ocp("terminal-penalty", arm, N=60, h=0.05, dynamics=dyn)
        runs[dyn] = SQPSolver(ocp).solve()
    a, b = runs["compiled"], runs["interpreted"]
    assert a.dynamics == "compiled" and b.dynamics == "pinocchio"
    assert a.converged and b.converged and a.iterations == b.iterations
    assert abs(a.objective - b.objective) <= 1e-9 * abs(b.objective)
    assert np.max(np.abs(a.U - b.U)) < 1e-6


@needs_cc
def test_min_time_free_time_path_agrees():
    arm = Arm.from_urdf()
    res = {
        dyn: SQPSolver(make_ocp("min-time", arm, N=40, dynamics=dyn)).solve()
        for dyn in ("compiled", "interpreted")
    }
    assert res["compiled"].converged and res["interpreted"].converged
    assert abs(res["compiled"].t_final - res["interpreted"].t_final) < 1e-8


@needs_cc
def test_closed_loop_inputs_equal_across_paths():
    arm = Arm.from_urdf()
    out = {
        dyn: run_closed_loop(ClosedLoopConfig(max_samples=15, dynamics=dyn), arm)
        for dyn in ("compiled", "interpreted")
    }
    assert out["compiled"].dynamics == "compiled"
    assert np.max(np.abs(out["compiled"].U - out["interpreted"].U)) < 1e-8


# -- the cache (subprocesses) -----------------------------------------------------------------
_PROBE = """
import json, sys
from arm_sqp import Arm
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import make_step_kernel
k = make_step_kernel(Arm.from_urdf(sys.argv[1]), Integrator("rk4", 2))
print(json.dumps({"path": k.path, "note": k.note, "cached": k.build.cached,
                  "file": str(k.build.path), "err": k.check_error}))
"""


def _probe(urdf: Path, cache: Path) -> dict:
    env = dict(os.environ, ARM_SQP_CACHE=str(cache), PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(urdf)], capture_output=True, text=True, env=env,
        timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@needs_cc
def test_cache_hit_miss_invalidation_and_corruption(tmp_path):
    cache, urdf = tmp_path / "cache", tmp_path / "arm.urdf"
    text = PACKAGED_URDF.read_text()
    urdf.write_text(text)
    first = _probe(urdf, cache)
    assert first["path"] == "compiled" and first["cached"] is False  # miss: built
    second = _probe(urdf, cache)
    assert second["cached"] is True and second["file"] == first["file"]  # hit
    # the same dynamics in a different file text (a comment) is still a hit
    urdf.write_text(text.replace("<robot", "<!-- edited -->\n<robot", 1))
    assert _probe(urdf, cache)["cached"] is True
    # a changed link mass is a different model: a miss, another library
    assert 'mass value="50.0"' in text
    urdf.write_text(text.replace('mass value="50.0"', 'mass value="51.0"', 1))
    changed = _probe(urdf, cache)
    assert changed["cached"] is False and changed["file"] != first["file"]
    # a corrupted library is detected, rebuilt and passes the check again
    urdf.write_text(text)
    lib = Path(first["file"])
    lib.write_bytes(lib.read_bytes()[:1000] + b"garbage")
    rebuilt = _probe(urdf, cache)
    assert rebuilt["cached"] is False and rebuilt["path"] == "compiled"
    assert rebuilt["err"] < 1e-12
    assert _probe(urdf, cache)["cached"] is True


@needs_cc
def test_kernel_survives_pickling():
    import pickle

    arm = Arm.from_urdf()
    kernel = make_step_kernel(arm, Integrator("heun", 2))
    X, U, h = check_states(arm, 4, np.random.default_rng(8))
    copy = pickle.loads(pickle.dumps(kernel))
    assert np.array_equal(copy.sensitivities(X, U, h)[1], kernel.sensitivities(X, U, h)[1])


@needs_cc
@pytest.mark.parametrize("name", ["two-link", "ur5"])
@pytest.mark.parametrize("kind", ["terminal-penalty", "terminal-constraint"])
def test_compiled_linearisation_rows_equal_the_numpy_ones(name, kind):
    """Fixed time: sensitivities, Jacobian values and residuals in one compiled call, the same
    bits as the batched sensitivities with the rows written in numpy; a moved start state is
    seen (the call reads x0 in place)."""
    from arm_sqp.ocp.transcription import MultipleShooting

    arm = ARMS[name]()
    mid = np.r_[-np.pi / 2, 0.0, 0.0, 0.0]  # hanging: the goal can be held
    if name != "two-link":
        mid = np.r_[0.5 * (arm.position_lower + arm.position_upper), np.zeros(arm.nq)]
    ms = MultipleShooting(make_ocp(kind, arm, integrator="rk4", N=12, h=0.05, x0=mid, x_goal=mid))
    assert ms._rows_in_c is not None
    rng = np.random.default_rng(5)
    z = ms.initial_guess() + 0.01 * rng.standard_normal(ms.nz)
    plan = ms._rows_in_c
    for x0 in (mid, mid + 0.1):
        ms.set_initial_state(x0)
        got = ms.linearize(z)
        ms._rows_in_c = None
        want = ms.linearize(z)
        ms._rows_in_c = plan
        assert np.array_equal(got.constraints[: arm.nx], z[: arm.nx] - x0)
        for field in ("objective", "gradient", "constraints", "jac_values", "F", "Fx", "Fu"):
            assert np.array_equal(getattr(got, field), getattr(want, field)), field
    free = MultipleShooting(make_ocp("min-time", arm, N=12, x0=mid, x_goal=mid))
    assert free._rows_in_c is None  # free time: T columns, the numpy path
