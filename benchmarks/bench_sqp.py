"""SQP (every QP backend) against prebuilt CasADi + IPOPT on the report's OCPs, and scaling in N.

Run ``python benchmarks/bench_sqp.py`` (``--quick`` for fewer repeats, ``--json FILE`` to save
the numbers).  Two parts:

1. For each OCP -- (12) RK4 N = 60 h = 0.05 s, (16) Heun N = 30 h = 0.10 s, (16) RK4 N = 60
   h = 0.05 s (the closed-loop target case), (20) and (22) Heun N = 100 -- solve from the
   default guess (straight line + gravity compensation, ``t_f = 3`` s) with ``SQPSolver`` for
   every backend of :func:`arm_sqp.qp.available_backends` (the packaged URDF's model on the
   compiled path, generated C built before timing) and with the independent peer
   ``tests/casadi_peer.py`` (closed form with the exact parameters, ``nlpsol`` built once with
   ``expand=True``); the row ``sqp-pin/osqp`` is the SQP with the same model on the
   interpreted Pinocchio path, ``sqp-cf/osqp`` the SQP on the closed-form model in numpy.
   Runs are interleaved (each repeat runs IPOPT and every SQP once) so that load on the shared
   machine hits all alike.
   Times are medians over the repeats: SQP ``res.timings["total"]`` (a fresh solver per run,
   so the QP setup counts); IPOPT the ``solver(...)`` call only.  The ratio and the objective
   difference are taken against IPOPT from the same default guess.  For (22) IPOPT from
   ``t_f = 3`` s ends in a worse local minimum, so a second IPOPT row starts from ``t_f = 2`` s.
2. SQP time per iteration on OCP (16) RK4 for N = 30 ... 480 (h = 3 / N) with OSQP and one
   interior-point backend, and the fitted slope of log(time / iteration) against log(N).

IPOPT is built with ``bound_relax_factor = 0`` (its default 1e-8 lets it exceed the velocity
bound slightly), so both solvers solve the same problem; see ``tests/test_sqp.py``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import casadi  # noqa: E402

import arm_sqp  # noqa: E402
from arm_sqp import Arm, LagrangianArm  # noqa: E402
from arm_sqp.ocp import REPORT_GOAL, REPORT_X0, make_ocp  # noqa: E402
from arm_sqp.qp import available_backends  # noqa: E402
from arm_sqp.sqp import SQPOptions, SQPSolver  # noqa: E402
from casadi_peer import EXACT_PARAMS, CasadiOCP  # noqa: E402

# (label, OCP name, integrator, N, h or None for free time)
CASES = [
    ("(12) rk4 N60", "terminal-constraint", "rk4", 60, 0.05),
    ("(16) heun N30", "terminal-penalty", "heun", 30, 0.10),
    ("(16) rk4 N60", "terminal-penalty", "rk4", 60, 0.05),
    ("(20) heun N100", "min-time", "heun", 100, None),
    ("(22) heun N100", "energy-time", "heun", 100, None),
]
SCALING_N = (30, 60, 120, 240, 480)
INTERIOR_POINT = ("piqp", "clarabel", "proxqp")  # first one available is used in part 2
SLOW_S = 2.0  # [s] a first run longer than this gets fewer repeats
# as in tests/test_sqp.py: ProxQP fails ("not found") on (16)'s subproblems at eps_abs <= 1e-8
QP_SETTINGS: dict[str, dict] = {"proxqp": dict(eps_abs=1e-7)}


def build_ocp(model, kind: str, integrator: str, N: int, h: float | None, **extra):
    kw = dict(integrator=integrator, N=N, x0=REPORT_X0, x_goal=REPORT_GOAL, **extra)
    if h is not None:
        kw["h"] = h
    return make_ocp(kind, model, **kw)


def value(res, kind: str) -> float:
    """What the OCP minimises: t_f for min-time, the objective otherwise."""
    return res.t_final if kind == "min-time" else res.objective


def sqp_options(backend: str) -> SQPOptions:
    return SQPOptions(qp_solver=backend, qp_settings=QP_SETTINGS.get(backend, {}))


def _sqp_row(label: str, ocp, res, times: list[float]) -> dict:
    return dict(
        solver=label,
        iterations=res.iterations,
        time_ms=1e3 * float(np.median(times)),
        runs=len(times),
        value=value(res, ocp.name),
        status=res.status,
        qp_iterations=res.qp_iterations,
        timings_ms={k: 1e3 * v for k, v in res.timings.items()},
    )


def _ipopt_row(label: str, kind: str, res, times: list[float]) -> dict:
    return dict(
        solver=label,
        iterations=res.iterations,
        time_ms=1e3 * float(np.median(times)),
        runs=len(times),
        value=res.t_final if kind == "min-time" else res.objective,
        status=res.status,
    )


def run_case(
    peer: CasadiOCP,
    kind: str,
    solvers: list[tuple[str, object, str]],
    repeats: int,
    ipopt_starts: tuple[float, ...],
) -> list[dict]:
    """Round-robin timing: each repeat runs IPOPT (every start) and every SQP solver once, so
    that load on this shared machine hits all of them alike.  Slow solvers stop early."""
    runs = {label: [] for label, _, _ in solvers}
    runs.update({f"ipopt@{tf}": [] for tf in ipopt_starts})
    last = {}
    for r in range(repeats):
        for tf in ipopt_starts:
            res = peer.solve(REPORT_X0, tf_init=tf)
            runs[f"ipopt@{tf}"].append(res.solve_time_s)
            last[f"ipopt@{tf}"] = res
        for label, ocp, backend in solvers:
            t = runs[label]
            if r >= 1 and (t[0] > 10 * SLOW_S or (r >= 2 and t[0] > SLOW_S)):
                continue  # slow case: two runs are enough, one if very slow
            res = SQPSolver(ocp, sqp_options(backend)).solve()
            t.append(res.timings["total"])
            last[label] = res
    rows = []
    for tf in ipopt_starts:
        label = "ipopt" if tf == 3.0 else f"ipopt tf0={tf:g}"
        rows.append(_ipopt_row(label, kind, last[f"ipopt@{tf}"], runs[f"ipopt@{tf}"]))
    for label, ocp, _ in solvers:
        rows.append(_sqp_row(label, ocp, last[label], runs[label]))
    return rows


def part_comparison(arm, closed_form, backends: list[str], repeats: int) -> list[dict]:
    rows = []
    header = (
        f"{'ocp':<16}{'solver':<17}{'iter':>5}{'median [ms]':>13}{'runs':>5}{'/ ipopt':>9}"
        f"{'rel. diff':>12}  status"
    )
    print(header)
    print("-" * len(header))
    for label, kind, integ, N, h in CASES:
        peer = CasadiOCP(
            kind,
            integrator=integ,
            N=N,
            h=0.05 if h is None else h,
            params=EXACT_PARAMS,
            x_goal=REPORT_GOAL,
            ipopt_options={"bound_relax_factor": 0.0},
        )
        ocp = build_ocp(arm, kind, integ, N, h)
        solvers = [(f"sqp/{b}", ocp, b) for b in backends]
        pin_ocp = build_ocp(arm, kind, integ, N, h, dynamics="interpreted")
        solvers.append(("sqp-pin/osqp", pin_ocp, "osqp"))
        # the same closed-form model as inside CasADi: the like-for-like comparison
        solvers.append(("sqp-cf/osqp", build_ocp(closed_form, kind, integ, N, h), "osqp"))
        starts = (3.0, 2.0) if kind == "energy-time" else (3.0,)
        case_rows = run_case(peer, kind, solvers, repeats, starts)
        ref = case_rows[0]
        for row in case_rows:
            row["ocp"] = label
            row["ratio_to_ipopt"] = row["time_ms"] / ref["time_ms"]
            row["rel_diff_to_ipopt"] = (row["value"] - ref["value"]) / abs(ref["value"])
            print(
                f"{label:<16}{row['solver']:<17}{row['iterations']:>5}{row['time_ms']:>13.2f}"
                f"{row['runs']:>5}{row['ratio_to_ipopt']:>9.2f}{row['rel_diff_to_ipopt']:>12.2e}"
                f"  {row['status']}",
                flush=True,
            )
        rows.extend(case_rows)
    print("(rel. diff: (value - IPOPT's) / |IPOPT's|, value = t_f for (20), objective otherwise;")
    print(" for (22) the IPOPT row from t_f = 3 s is a worse local minimum, see tests/test_sqp.py)")
    return rows


def part_scaling(arm, backends: list[str], repeats: int) -> dict:
    print()
    print("SQP time per iteration, OCP (16) RK4, t_f = 3 s, h = 3 / N")
    header = (
        f"{'backend':<10}{'N':>5}{'iter':>5}{'total [ms]':>12}{'ms / iter':>11}"
        f"{'linearize':>11}{'qp_solve':>10}  status"
    )
    print(header)
    print("-" * len(header))
    out: dict = {}
    for backend in backends:
        rows = []
        for N in SCALING_N:
            ocp = build_ocp(arm, "terminal-penalty", "rk4", N, 3.0 / N)
            per_it, res = [], None
            for _ in range(repeats):
                res = SQPSolver(ocp, sqp_options(backend)).solve()
                per_it.append(res.timings["total"] / max(res.iterations, 1))
                if res.timings["total"] > SLOW_S:  # one run of a slow case is enough
                    break
            its = max(res.iterations, 1)
            row = dict(
                N=N,
                iterations=res.iterations,
                status=res.status,
                total_ms=1e3 * res.timings["total"],
                ms_per_iteration=1e3 * float(np.median(per_it)),
                linearize_ms_per_iteration=1e3 * res.timings["linearize"] / its,
                qp_solve_ms_per_iteration=1e3 * res.timings["qp_solve"] / its,
            )
            rows.append(row)
            print(
                f"{backend:<10}{N:>5}{row['iterations']:>5}{row['total_ms']:>12.1f}"
                f"{row['ms_per_iteration']:>11.2f}{row['linearize_ms_per_iteration']:>11.2f}"
                f"{row['qp_solve_ms_per_iteration']:>10.2f}  {row['status']}",
                flush=True,
            )
        n = np.array([r["N"] for r in rows], dtype=float)
        t = np.array([r["ms_per_iteration"] for r in rows])
        slope = float(np.polyfit(np.log(n), np.log(t), 1)[0])
        out[backend] = dict(rows=rows, loglog_slope=slope)
    for backend, data in out.items():
        print(f"log-log slope of time / iteration vs N, {backend}: {data['loglog_slope']:.2f}")
    print("(linear growth in N is a slope of 1)")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (2, scaling 1)")
    parser.add_argument("--repeats", type=int, default=None, help="runs per solver (default 5)")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = parser.parse_args()
    repeats = args.repeats or (2 if args.quick else 5)
    scale_repeats = 1 if args.quick else 3

    backends = available_backends()
    ip = next((b for b in INTERIOR_POINT if b in backends), None)
    print(
        f"arm_sqp {arm_sqp.__version__} SQP benchmark; python {platform.python_version()}, "
        f"numpy {np.__version__}, casadi {casadi.__version__}; {platform.machine()}, "
        f"{platform.system()}"
    )
    print(f"QP backends: {', '.join(backends)}; repeats {repeats}; QP settings {QP_SETTINGS}")
    print()
    arm = Arm.from_urdf()
    for _, kind, integ, N, h in CASES:  # build (or load) the compiled kernels before timing
        SQPSolver(build_ocp(arm, kind, integ, N, h))
    dyn = SQPSolver(build_ocp(arm, *CASES[0][1:])).ms.kernel
    print(f"model path of the sqp/* rows: {dyn.path} {dyn.note}".rstrip())
    t0 = time.perf_counter()
    comparison = part_comparison(arm, LagrangianArm.exact(), backends, repeats)
    scaling = part_scaling(arm, ["osqp"] + ([ip] if ip else []), scale_repeats)
    print(f"\nbenchmark wall time {time.perf_counter() - t0:.1f} s")
    if args.json:
        payload = dict(
            python=platform.python_version(),
            numpy=np.__version__,
            casadi=casadi.__version__,
            backends=backends,
            repeats=repeats,
            comparison=comparison,
            scaling=scaling,
        )
        Path(args.json).write_text(json.dumps(payload, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
