"""Pinocchio against the report's closed-form B, C, G (its eq. 8), and the sign of c1.

The packaged URDF is the report's two-link arm.  ``Arm.from_urdf()`` evaluates it with
Pinocchio (CRBA for B, ``computeCoriolisMatrix`` for C, generalised gravity for G), while
``LagrangianArm`` is eq. 8 typed in by hand.  At random states both must agree to rounding.

Table I prints c1 = -25; with eq. 8's C that sign makes the unforced arm gain or lose
energy.  The energy check below simulates the arm with zero torque (scipy's DOP853, not the
package's integrators) and compares the energy drift of c1 = +25 and c1 = -25.

    python examples/compare_closed_form.py            # 10,000 random states, 3 s of motion
    python examples/compare_closed_form.py --quick    # 300 states, 1 s
"""

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from scipy.integrate import solve_ivp

import arm_sqp

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="fewer states, shorter simulation")
parser.add_argument("--out", type=Path, default=Path("arm_sqp_out"), help="folder for the figure")
args = parser.parse_args()

pin_arm = arm_sqp.Arm.from_urdf()  # Pinocchio on urdf/two_link.urdf
closed = arm_sqp.LagrangianArm.exact()  # eq. 8, unrounded (b1 = 200.01, g2 = 245.25), c1 = +25
table_i = arm_sqp.LagrangianArm.table_i()  # eq. 8 with Table I as printed: c1 = -25

# -- 1. B, C, G and ddq at random states -------------------------------------------------------
rng = np.random.default_rng(0)
n = 300 if args.quick else 10_000
Q = rng.uniform(-2 * np.pi, 2 * np.pi, (n, 2))  # [rad]
V = rng.uniform(-1.5 * np.pi, 1.5 * np.pi, (n, 2))  # [rad/s], the report's velocity bound
T = rng.uniform(-1000, 1000, (n, 2))  # [Nm], the report's torque bound

pin_terms = {  # Pinocchio is evaluated one state at a time
    "B": np.array([pin_arm.mass_matrix(q) for q in Q]),
    "C": np.array([pin_arm.coriolis_matrix(q, v) for q, v in zip(Q, V, strict=True)]),
    "G": np.array([pin_arm.gravity(q) for q in Q]),
    "ddq": pin_arm.forward_dynamics(Q, V, T),
}


def closed_terms(model):  # the closed form takes the whole batch at once
    return {
        "B": model.mass_matrix(Q),
        "C": model.coriolis_matrix(Q, V),
        "G": model.gravity(Q),
        "ddq": model.forward_dynamics(Q, V, T),
    }


def worst_relative_error(a, b):
    """max over states of ||a - b|| / max(||b||, 1) (Frobenius norm per state)."""
    axes = tuple(range(1, a.ndim))
    scale = np.maximum(np.sqrt((b**2).sum(axis=axes)), 1.0)
    return float((np.sqrt(((a - b) ** 2).sum(axis=axes)) / scale).max())


print(f"Pinocchio vs closed form at {n} random states: worst relative error")
print(f"{'term':>5}  {'c1 = +25 (physical)':>20}  {'Table I as printed':>20}")
physical, printed = closed_terms(closed), closed_terms(table_i)
for key in pin_terms:
    e_phys = worst_relative_error(pin_terms[key], physical[key])
    e_print = worst_relative_error(pin_terms[key], printed[key])
    print(f"{key:>5}  {e_phys:20.2e}  {e_print:20.2e}")

# -- 2. Energy of the unforced arm: which sign of c1 conserves it? ------------------------------
# E = 1/2 dq' B(q) dq + V(q), with V = g1 sin q1 + g2 sin(q1 + q2) so that G = dV/dq.
x0 = np.array([-5.0, -4.0, 1.0, -2.0])
t_end = 1.0 if args.quick else 3.0
t = np.linspace(0.0, t_end, 301)
models = {"Pinocchio": pin_arm, "closed form, c1 = +25": closed, "Table I, c1 = -25": table_i}
fig = Figure(figsize=(8, 4.5), layout="constrained")
ax = fig.add_subplot()
print(f"\nenergy drift of the unforced arm over {t_end:g} s, max |E(t) - E(0)| / |E(0)|:")
drifts = {}
for label, model in models.items():
    sol = solve_ivp(
        lambda _t, x, m=model: m.dynamics(x, np.zeros(2)), (0, t_end), x0, "DOP853", t_eval=t,
        rtol=1e-11, atol=1e-11,
    )  # fmt: skip
    q, dq = sol.y[:2].T, sol.y[2:].T
    B = np.array([model.mass_matrix(qk) for qk in q])
    g = closed if model is pin_arm else model  # g1, g2 of the URDF are the unrounded ones
    E = 0.5 * np.einsum("ki,kij,kj->k", dq, B, dq)
    E += g.g1 * np.sin(q[:, 0]) + g.g2 * np.sin(q[:, 0] + q[:, 1])
    drift = (E - E[0]) / abs(E[0])
    drifts[label] = np.abs(drift).max()
    print(f"  {label:<24} {drifts[label]:.2e}")
    ax.plot(
        sol.t, drift, label=f"{label} (max {drifts[label]:.0e})", lw=3 if model is pin_arm else 1.5
    )
plus, minus = drifts["closed form, c1 = +25"], drifts["Table I, c1 = -25"]
sign = "+25" if plus < minus else "-25"
print(f"sign of c1 that conserves energy: c1 = {sign} (drift {min(plus, minus):.1e} against "
      f"{max(plus, minus):.1e} for the other sign)")  # fmt: skip
ax.set(xlabel="time [s]", ylabel="(E(t) - E(0)) / |E(0)|", title="Energy of the unforced arm")
ax.grid(alpha=0.3)
ax.legend()
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "compare_closed_form_energy.png", dpi=110)
print(f"\nfigure: {args.out / 'compare_closed_form_energy.png'}")
