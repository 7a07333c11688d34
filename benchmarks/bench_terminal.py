"""Issue 13: certified terminal ingredients against the report's P = 1e8, in one run.

Prints, for the report's arm (Q = 10 I, R = 0.1 I, upright goal, RK4, h = 0.05 s) and, with
``--ur5``, for the UR5 at rest at (0, -pi/2, 0, -pi/2, 0, 0):

* P's eigenvalues, K, alpha and the certificate, for kappa in 0.01 ... 1 (what the margin does
  to the region);
* N_min: the shortest horizon whose OCP from the report's x0 is solved with x_N in X_f;
* the QP's condition numbers (Hessian, KKT) with P = 1e8 and with the Lyapunov P;
* the closed loops (nominal, N = N_min + 5) with both: convergence time, closed-loop cost,
  RTI step time (median), whether every plan met its terminal constraint, and the decrease and
  invariance checks at every sample whose state lies in X_f;
* with ``--plot DIR``: the X_f slice with both loops entering it, and V_f / the optimal cost
  along the loops.

    python benchmarks/bench_terminal.py [--plot out/] [--ur5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from arm_sqp import Arm, load_robot, make_ocp
from arm_sqp.mpc import ClosedLoopConfig
from arm_sqp.mpc.stability import (
    qp_condition,
    run_terminal_loop,
    shortest_horizon,
    terminal_region_ocp,
)
from arm_sqp.ocp.terminal import terminal_ingredients
from arm_sqp.sqp import SQPSolver

KAPPAS = (0.01, 0.03, 0.1, 0.3, 1.0)
UR5_OFFSET = np.array([0.2, 0.1, -0.1, 0.1, 0.2, -0.2])
UR5_REST = np.concatenate([[0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0], np.zeros(6)])


def ingredients_table(base) -> None:
    print("kappa   alpha      limited by  worst margin  successor level  time")
    for kappa in KAPPAS:
        t0 = time.perf_counter()
        ing = terminal_ingredients(base, "lyapunov", kappa)
        c = ing.certificate
        print(f"{kappa:5.2f}  {c.alpha:9.4g}  {c.limited_by:10s}  {c.worst_margin:12.3g}  "
              f"{c.max_successor_level:15.3f}  {time.perf_counter() - t0:.1f} s")  # fmt: skip
    lqr = terminal_ingredients(base, "lqr", samples=2000)
    print(f"Riccati P alone (kappa 0): alpha {lqr.alpha:g} ({lqr.certificate.limited_by})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", metavar="DIR")
    ap.add_argument("--ur5", action="store_true", help="also the UR5 ingredients")
    args = ap.parse_args()
    arm = Arm.from_urdf()
    base = make_ocp("terminal-penalty", arm)
    print("== report's arm: terminal ingredients per kappa")
    ingredients_table(base)
    ing = terminal_ingredients(base)
    with np.printoptions(precision=4, linewidth=110):
        print(f"default kappa {ing.kappa:g}: P eigenvalues {np.linalg.eigvalsh(ing.P)}")
        print(f"K =\n{ing.K}")
    c = ing.certificate
    print(f"alpha = {ing.alpha:.6g}, certificate: {c.samples} states, seed {c.seed}, "
          f"{c.local_searches} local searches, worst margin {c.worst_margin:.3g}, "
          f"spectral radius of A + BK {ing.spectral_radius:.4f}")  # fmt: skip
    t0 = time.perf_counter()
    hs = shortest_horizon(arm, ing, base.x0, N_max=60)
    tried = ", ".join(f"{n}: {s} ({lv:.3g})" for n, (s, lv) in sorted(hs.tried.items()))
    print(f"N_min = {hs.N_min} ({time.perf_counter() - t0:.0f} s; N: status (V_f/alpha) {tried})")
    N = (hs.N_min or 55) + 5
    print(f"== QP condition numbers at N = {N} (at the guess / at the solution)")
    for label, ocp in (("P = 1e8", make_ocp("terminal-penalty", arm, N=N)),
                       ("Lyapunov P + X_f", terminal_region_ocp(arm, ing, N=N))):  # fmt: skip
        s = SQPSolver(ocp)
        r = s.solve()
        a, b = qp_condition(s), qp_condition(s, r.z)
        print(f"{label:17s}: {r.status} in {r.iterations}, objective {r.objective:.8g}; "
              f"Hessian {a['hessian']:.3g}, KKT {a['kkt']:.3g} / {b['kkt']:.3g}")  # fmt: skip
    print(f"== closed loops (nominal, N = {N}, the report's Table III otherwise)")
    cfg = ClosedLoopConfig(scenario="nominal", N=N)
    loops = {}
    for term in ("penalty", "lqr"):
        out = run_terminal_loop(cfg, arm, ing, term)
        loops[term] = out
        r, rc = out["result"], out["region_check"]
        print(f"{term:8s}: {r.status}, converged at {r.convergence_time_s} s, closed-loop cost "
              f"{out['closed_loop_cost']:.6g}, RTI step median {1e3 * np.median(r.step_s):.3f} "
              f"ms; QPs all solved {out['qp_feasible']}; plans in X_f from sample "
              f"{out['first_terminal_feasible']} (max V_f(x_N)/alpha "
              f"{out['plan_level'].max():.3g}); "
              f"{rc['samples_inside']} samples in X_f: min decrease margin {rc['min_margin']}, "
              f"max successor level {rc['max_successor_level']}, law in bounds "
              f"{rc['law_in_bounds']}")  # fmt: skip
    if args.plot:
        from pathlib import Path

        from arm_sqp.viz.plots import save
        from arm_sqp.viz.plots_terminal import plot_terminal_region, plot_terminal_values

        d = Path(args.plot)
        X = {"P = 1e8" if k == "penalty" else "Lyapunov P + X_f": v["result"].X
             for k, v in loops.items()}  # fmt: skip
        print("wrote", save(plot_terminal_region(ing, X), d / "terminal_region.png"))
        runs = {("P = 1e8" if k == "penalty" else "Lyapunov P + X_f"):
                (v["times"], v["V_f"], v["plan_cost"]) for k, v in loops.items()}  # fmt: skip
        print("wrote", save(plot_terminal_values(runs, ing.alpha), d / "terminal_values.png"))
    if args.ur5:
        print("== UR5 at rest (0, -pi/2, 0, -pi/2, 0, 0)")
        ur5 = load_robot("ur5")
        ingredients_table(make_ocp("terminal-penalty", ur5, x0=UR5_REST, x_goal=UR5_REST))
        u_ing = terminal_ingredients(make_ocp("terminal-penalty", ur5, x0=UR5_REST,
                                              x_goal=UR5_REST))  # fmt: skip
        x0 = UR5_REST.copy()
        x0[:6] += UR5_OFFSET
        hs = shortest_horizon(ur5, u_ing, x0, N_max=40)
        print(f"UR5 from q_goal + {UR5_OFFSET}: N_min = {hs.N_min}")
        cfg = ClosedLoopConfig(scenario="nominal", N=hs.N_min + 5, x0=tuple(x0),
                               x_goal=tuple(UR5_REST), max_samples=100)  # fmt: skip
        for term in ("penalty", "lqr"):
            out = run_terminal_loop(cfg, ur5, u_ing, term)
            r, rc = out["result"], out["region_check"]
            print(f"{term:8s}: {r.status} at {r.convergence_time_s} s, closed-loop cost "
                  f"{out['closed_loop_cost']:.6g}, RTI step median "
                  f"{1e3 * np.median(r.step_s):.3f} ms, QPs all solved {out['qp_feasible']}, "
                  f"{rc['samples_inside']} samples in X_f, min margin {rc['min_margin']:.3g}, "
                  f"max successor level {rc['max_successor_level']:.3g}")  # fmt: skip


if __name__ == "__main__":
    main()
