"""Cost of the batched integrator step with exact sensitivities: compiled, Pinocchio, CasADi.

Run ``python benchmarks/bench_dynamics.py`` (``--quick`` for fewer arms and repeats).  Prints

1. the two-link arm, one RK4 interval with sensitivities (A, B, dF/dh) for every interval of the
   report's OCP (N = 60), with 1 and 2 substeps (the closed loop uses 2), median time per call:
   the compiled kernel (generated C through ctypes, preallocated outputs), the interpreted
   Pinocchio path (``computeABADerivatives`` per stage from Python plus numpy RK algebra), the
   closed form in numpy, and CasADi's own evaluation of the same step with its Jacobian on the
   closed form (SX virtual machine, ``map`` over the intervals, called from numpy: what a
   CasADi user without code generation gets, conversions included);
2. for each arm (two-link, UR5, Panda with fingers locked, Z1 with gripper locked): the size of
   the generated code, the first build (symbolic model, code generation, gcc, check) in a fresh
   cache directory, the cached load of a new process's first kernel (dlopen and the check
   against Pinocchio), and one RK4 x 2 step with sensitivities over N = 40 intervals, compiled
   against Pinocchio;
3. the worst relative error between Pinocchio and the closed form over random states.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import casadi as ca  # noqa: E402

from arm_sqp import Arm, LagrangianArm  # noqa: E402
from arm_sqp.dynamics import compiled, symbolic  # noqa: E402
from arm_sqp.dynamics.integrators import Integrator  # noqa: E402
from arm_sqp.dynamics.kernels import InterpretedKernel, make_step_kernel  # noqa: E402
from arm_sqp.model.robots import load_robot  # noqa: E402
from casadi_peer import EXACT_PARAMS, closed_form_dynamics, make_step  # noqa: E402

QMAX, VMAX, UMAX = 2 * np.pi, 1.5 * np.pi, 1000.0
ARMS = {
    "two-link": Arm.from_urdf,
    "ur5": lambda: load_robot("ur5"),
    "panda": lambda: load_robot("panda"),
    "z1": lambda: load_robot("z1"),
}


def random_states(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.hstack([rng.uniform(-QMAX, QMAX, (n, 2)), rng.uniform(-VMAX, VMAX, (n, 2))])
    return x, rng.uniform(-UMAX, UMAX, (n, 2))


def median_time(fun, repeats: int = 15) -> float:
    """Median over ``repeats`` of the time of one call [s]; each repeat lasts about 40 ms."""
    timer = timeit.Timer(fun)
    number, _ = timer.autorange()  # calls that take >= 0.2 s
    number = max(1, number // 5)
    return float(np.median(timer.repeat(repeat=repeats, number=number)) / number)


def fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    return f"{seconds * 1e3:8.3f} ms"


def casadi_step_sens(N: int, substeps: int) -> ca.Function:
    """CasADi's RK4 step of the closed form with its Jacobian wrt (x, u, h), mapped over N."""
    F = make_step(closed_form_dynamics(EXACT_PARAMS), "rk4", substeps)
    x, u, h = ca.SX.sym("x", 4), ca.SX.sym("u", 2), ca.SX.sym("h")
    xn = F(x, u, h)
    G = ca.Function("g", [x, u, h], [xn, ca.jacobian(xn, ca.vertcat(x, u, h))])
    return G.map(N)


def part_two_link(N: int, repeats: int) -> None:
    rng = np.random.default_rng(0)
    arm, exact = Arm.from_urdf(), LagrangianArm.exact()
    X, U = random_states(N, rng)
    h = np.full(N, 0.05)
    print(f"1. two-link arm, RK4 step with sensitivities over N = {N} intervals, h = 0.05 s")
    print(f"   {'path':<46}{'1 substep':>12}{'2 substeps':>12}{'/ compiled':>12}")
    rows: dict[str, list[float]] = {}
    for sub in (1, 2):
        integ = Integrator("rk4", sub)
        kern = make_step_kernel(arm, integ)
        assert kern.path == "compiled", kern.note
        out = tuple(np.empty_like(a) for a in kern.sensitivities(X, U, h))
        pin_k, cf_k = InterpretedKernel(arm, integ), InterpretedKernel(exact, integ)
        G = casadi_step_sens(N, sub)
        Xt, Ut = X.T.copy(), U.T.copy()
        cases = {
            "compiled (generated C, ctypes, out=)": lambda k=kern, o=out: k.sensitivities(
                X, U, h, out=o
            ),
            "Pinocchio (computeABADerivatives + numpy)": lambda k=pin_k: k.sensitivities(X, U, h),
            "closed form (numpy)": lambda k=cf_k: k.sensitivities(X, U, h),
            "CasADi SX VM, map(N), closed form": lambda G=G, Xt=Xt, Ut=Ut: G(Xt, Ut, 0.05),
        }
        for label, fun in cases.items():
            rows.setdefault(label, []).append(median_time(fun, repeats))
    base = rows["compiled (generated C, ctypes, out=)"]
    for label, (t1, t2) in rows.items():
        print(f"   {label:<46}{fmt(t1):>12}{fmt(t2):>12}{t2 / base[1]:>11.1f}x")


def part_arms(names: list[str], N: int, repeats: int) -> None:
    integ = Integrator("rk4", 2)
    print(f"\n2. per arm: RK4 x 2 substeps, N = {N}; first build in a fresh cache directory")
    print(
        f"   {'arm':<10}{'DoF':>4}{'instr.':>8}{'generate':>10}{'first build':>13}"
        f"{'cached load':>13}{'check err':>11}{'compiled':>12}{'Pinocchio':>12}{'ratio':>7}"
    )
    saved = os.environ.get("ARM_SQP_CACHE")
    with tempfile.TemporaryDirectory(prefix="arm_sqp_bench_") as tmp:
        os.environ["ARM_SQP_CACHE"] = tmp
        try:
            for name in names:
                arm = ARMS[name]()
                funs = symbolic.dynamics_functions(arm.model)
                instr = sum(f.n_instructions() for f in funs)
                t0 = time.perf_counter()
                compiled.generate_source(arm, integ)
                t_gen = time.perf_counter() - t0
                compiled._LOADED.clear()
                t0 = time.perf_counter()
                kern = compiled.compiled_kernel(arm, integ)
                t_first = time.perf_counter() - t0
                assert not kern.build.cached
                compiled._LOADED.clear()  # as a new process: load from disk, check again
                t0 = time.perf_counter()
                kern = compiled.compiled_kernel(arm, integ)
                t_cached = time.perf_counter() - t0
                assert kern.build.cached
                X, U, h = compiled.check_states(arm, N, np.random.default_rng(1))
                out = tuple(np.empty_like(a) for a in kern.sensitivities(X, U, h))
                args = (X, U, h)
                t_c = median_time(lambda k=kern, o=out, a=args: k.sensitivities(*a, out=o), repeats)
                ref = InterpretedKernel(arm, integ)
                t_p = median_time(lambda r=ref, a=args: r.sensitivities(*a), max(3, repeats // 3))
                print(
                    f"   {name:<10}{arm.nq:>4}{instr:>8}{t_gen:>9.2f}s{t_first:>12.2f}s"
                    f"{t_cached * 1e3:>11.1f}ms{kern.check_error:>11.1e}{fmt(t_c):>12}"
                    f"{fmt(t_p):>12}{t_p / t_c:>6.1f}x",
                    flush=True,
                )
        finally:
            if saved is None:
                os.environ.pop("ARM_SQP_CACHE", None)
            else:
                os.environ["ARM_SQP_CACHE"] = saved
    print("   (instr.: CasADi instructions of M, b and d tau/d[q, v]; generate: symbolic model")
    print("    and C source; first build: generate + gcc + check; cached load: dlopen + check)")


def part_errors(n: int) -> None:
    rng = np.random.default_rng(2)
    pin_arm, exact = Arm.from_urdf(), LagrangianArm.exact()
    X, U = random_states(n, rng)
    f_pin, A_pin, B_pin = pin_arm.dynamics_jacobians(X, U)
    f_cf, A_cf, B_cf = exact.dynamics_jacobians(X, U)

    def rel(a, b):
        axes = tuple(range(1, a.ndim))
        diff = np.sqrt(np.sum((a - b) ** 2, axis=axes))
        return float((diff / np.maximum(np.sqrt(np.sum(b**2, axis=axes)), 1.0)).max())

    errors = {"ddq": rel(f_pin, f_cf), "d xdot/dx": rel(A_pin, A_cf), "d xdot/du": rel(B_pin, B_cf)}
    text = ", ".join(f"{k} {v:.1e}" for k, v in errors.items())
    print(f"\n3. worst relative error, Pinocchio vs closed form, {n} random states: {text}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two-link and UR5 only, 5 repeats")
    args = parser.parse_args()
    repeats = 5 if args.quick else 15
    print(
        f"arm_sqp dynamics benchmark; python {platform.python_version()}, numpy "
        f"{np.__version__}, pinocchio {pin.__version__}, casadi {ca.__version__}, "
        f"cc {os.environ.get('CC', 'cc')}"
    )
    part_two_link(60, repeats)
    part_arms(["two-link", "ur5"] if args.quick else list(ARMS), 40, repeats)
    part_errors(2000 if args.quick else 10_000)


if __name__ == "__main__":
    main()
