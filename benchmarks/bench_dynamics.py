"""Cost of the batched dynamics and RK4 sensitivities on 60 shooting intervals, both models.

Run ``python benchmarks/bench_dynamics.py``.  Prints the median time per call (over many
repeats) of

* ``Integrator("rk4", 1)._step_sens`` (unchecked hot path) and ``.step_sensitivities``
  (checked) on 60 random states: one RK4 interval with exact sensitivities for every interval
  of the report's OCP (N = 60), i.e. 4 batched dynamics-plus-Jacobian evaluations;
* ``dynamics_jacobians`` on the same 60 states;
* one ``pin.computeABADerivatives`` call on the two-link arm, for reference;

for Pinocchio (``Arm.from_urdf()``) and the closed form (``LagrangianArm.exact()``), then the
worst relative error between the two models over 10,000 random states
(|q| <= 2 pi, |dq| <= 3 pi / 2, |tau| <= 1000).
"""

from __future__ import annotations

import argparse
import platform
import timeit

import numpy as np
import pinocchio as pin

from arm_sqp import Arm, LagrangianArm
from arm_sqp.integrators import Integrator

QMAX, VMAX, UMAX = 2 * np.pi, 1.5 * np.pi, 1000.0


def random_states(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.hstack([rng.uniform(-QMAX, QMAX, (n, 2)), rng.uniform(-VMAX, VMAX, (n, 2))])
    return x, rng.uniform(-UMAX, UMAX, (n, 2))


def median_time(fun, repeats: int = 25) -> float:
    """Median over ``repeats`` of the time of one call [s]; each repeat lasts about 40 ms."""
    timer = timeit.Timer(fun)
    number, _ = timer.autorange()  # calls that take >= 0.2 s
    number = max(1, number // 5)
    return float(np.median(timer.repeat(repeat=repeats, number=number)) / number)


def fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:9.1f} us"
    return f"{seconds * 1e3:9.3f} ms"


def rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Relative error per state: ||a - b|| / max(||b||, 1), norms over all but the first axis."""
    axes = tuple(range(1, a.ndim))
    diff = np.sqrt(np.sum((a - b) ** 2, axis=axes))
    return diff / np.maximum(np.sqrt(np.sum(b**2, axis=axes)), 1.0)


def worst_errors(pin_arm: Arm, exact: LagrangianArm, n: int, rng) -> dict[str, float]:
    X, U = random_states(n, rng)
    q, v = X[:, :2], X[:, 2:]
    B_pin = np.array([pin_arm.mass_matrix(qk) for qk in q])
    C_pin = np.array([pin_arm.coriolis_matrix(qk, vk) for qk, vk in zip(q, v, strict=True)])
    G_pin = np.array([pin_arm.gravity(qk) for qk in q])
    f_pin, A_pin, Bu_pin = pin_arm.dynamics_jacobians(X, U)
    f_cf, A_cf, Bu_cf = exact.dynamics_jacobians(X, U)
    return {
        "B": rel(B_pin, exact.mass_matrix(q)).max(),
        "C": rel(C_pin, exact.coriolis_matrix(q, v)).max(),
        "G": rel(G_pin, exact.gravity(q)).max(),
        "ddq": rel(f_pin[:, 2:], f_cf[:, 2:]).max(),
        "d xdot/dx": rel(A_pin, A_cf).max(),
        "d xdot/du": rel(Bu_pin, Bu_cf).max(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intervals", type=int, default=60, help="batch size (default 60)")
    parser.add_argument("--states", type=int, default=10_000, help="states for the error scan")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    pin_arm, exact = Arm.from_urdf(), LagrangianArm.exact()
    X, U = random_states(args.intervals, rng)
    h = 0.05
    h_arr = np.full(args.intervals, h)
    rk4 = Integrator("rk4", 1)

    print(f"arm_sqp dynamics benchmark: {args.intervals} intervals, RK4, h = {h} s")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, pinocchio {pin.__version__}"
    )
    print(f"{'':44s}{'Pinocchio Arm':>14s}{'LagrangianArm':>16s}")
    rows = [
        ("Integrator('rk4', 1)._step_sens", lambda m: lambda: rk4._step_sens(m, X, U, h_arr)),
        (".step_sensitivities (checked)", lambda m: lambda: rk4.step_sensitivities(m, X, U, h)),
        ("dynamics_jacobians", lambda m: lambda: m.dynamics_jacobians(X, U)),
        ("dynamics", lambda m: lambda: m.dynamics(X, U)),
    ]
    for label, make in rows:
        t_pin = median_time(make(pin_arm))
        t_cf = median_time(make(exact))
        print(f"  {label + f' ({args.intervals} states)':42s}{fmt(t_pin):>14s}{fmt(t_cf):>16s}")

    model, data = pin_arm.model, pin_arm.data
    q, v, tau = X[0, :2].copy(), X[0, 2:].copy(), U[0].copy()
    t_aba_d = median_time(lambda: pin.computeABADerivatives(model, data, q, v, tau))
    t_aba = median_time(lambda: pin.aba(model, data, q, v, tau))
    print(f"  {'pin.computeABADerivatives (1 state)':42s}{fmt(t_aba_d):>14s}")
    print(f"  {'pin.aba (1 state)':42s}{fmt(t_aba):>14s}")

    errors = worst_errors(pin_arm, exact, args.states, rng)
    print(f"worst relative error, Pinocchio vs closed form, {args.states} random states:")
    for key, value in errors.items():
        print(f"  {key:12s}{value:.3e}")
    print(f"  {'overall':12s}{max(errors.values()):.3e}")


if __name__ == "__main__":
    main()
