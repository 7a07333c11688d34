"""``arm-sqp reproduce``: every number the report states beside the package's value.

Each row is one claim of the report, the package's value in the same setting (computed when
the command runs, nothing stored), and an evidence column that explains a difference with
numbers measured here: by this command (``[here]``) or, where the package cannot pose the
variant, by the independent CasADi + IPOPT reference of issue 8 (``[IPOPT, issue 8]``).  The
table is printed and written as Markdown (``--out``, default ``reproduction.md``); the
README's "Reproducing the report" section holds it.

``--quick`` (the test suite's mode) runs every row with the closed-form model (the URDF
reproduces it exactly, ``tests/test_model.py``) instead of Pinocchio; it skips nothing.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import InputError
from .solve import json_line

DEFAULT_OUT = "reproduction.md"
HEADER = ("claim of the report", "report", "arm_sqp", "setting", "evidence for the difference")


def add_parser(subparsers) -> None:
    """Add ``reproduce`` to the ``arm-sqp`` sub-parsers."""
    p = subparsers.add_parser(
        "reproduce",
        help="every number of the report beside the package's value, as a Markdown table",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Recompute every number the report states (Table I, the open-loop claims, the\n"
            "free-time optima, the closed-loop convergence times and the noisy runs) in the\n"
            "report's setting, print the table and write it as Markdown.  Each difference is\n"
            "explained by a measured number.  Takes about 20 s (--quick: about 15 s).\n\n"
            "Exit code: 0 when every row was computed; 2 for bad input."
        ),
    )
    p.add_argument(
        "--out", default=DEFAULT_OUT, metavar="FILE",
        help=f"Markdown file to write (default {DEFAULT_OUT})",
    )  # fmt: skip
    p.add_argument(
        "--quick", action="store_true",
        help="the closed-form model instead of Pinocchio (the test suite's mode)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="last line of stdout: the rows as JSON")
    p.set_defaults(func=run)


# -- the rows -----------------------------------------------------------------------------------
def _table_i(model) -> list[list[str]]:
    """Table I from the model (Pinocchio on the URDF, or the closed form)."""
    from ..integrators import Integrator
    from ..lagrangian import LagrangianArm

    def B(q2):
        return np.asarray(model.mass_matrix(np.array([0.3, q2])))

    b1, b2 = B(np.pi / 2)[0, 0], B(0.0)[0, 0] - B(np.pi / 2)[0, 0]
    b3, b4 = B(np.pi / 2)[0, 1], B(0.0)[0, 1] - B(np.pi / 2)[0, 1]
    b5 = B(0.3)[1, 1]
    C = np.asarray(model.coriolis_matrix(np.array([0.0, np.pi / 2]), np.array([0.0, 1.0])))
    c1 = -C[0, 0]  # C11 = -c1 sin(q2) dq2
    G0 = np.asarray(model.gravity(np.zeros(2)))
    g2, g1 = G0[1], G0[0] - G0[1]
    # centre-of-mass distances: the gravity torque of link 2 alone is m2 g l2
    x0, U = np.array([-5.0, -4.0, 1.0, -2.0]), np.zeros((3000, 2))
    drift = {}
    for name, m in (("physical", LagrangianArm.exact()), ("table", LagrangianArm.table_i())):
        E = m.energy(Integrator("rk4").simulate(m, x0, U, 1e-3))
        drift[name] = float(np.abs(E - E[0]).max() / abs(E[0]))
    src = "Pinocchio on urdf/two_link.urdf" if type(model).__name__ == "Arm" else "closed form"
    rows = []
    for name, report, value in (
        ("b1 [kg m^2]", 200.0, b1), ("b2 [kg m^2]", 50.0, b2), ("b3 [kg m^2]", 23.5, b3),
        ("b4 [kg m^2]", 25.0, b4), ("b5 [kg m^2]", 122.5, b5), ("g1 [Nm]", 784.8, g1),
        ("g2 [Nm]", 245.3, g2),
    ):  # fmt: skip
        rows.append([name, f"{report:.1f}", f"{value:.3f}", src, _rounding(value, report)])
    rows.insert(5, [
        "c1", "-25.0", f"{c1:+.3f}", src,
        f"sign: unforced energy drift over 3 s from (-5, -4, 1, -2) is {drift['physical']:.1e} "
        f"(relative) with +25 and {drift['table']:.2f} with Table I's -25 [here]; only +25 "
        "conserves energy",
    ])  # fmt: skip
    return rows


def _rounding(value: float, report: float) -> str:
    """Evidence for a parameter printed with one decimal."""
    if abs(value - report) < 1e-9 * max(1.0, abs(report)):
        return "agrees"
    if abs(value - report) <= 0.05 + 1e-12:
        return (
            f"the unrounded value of the Siciliano et al. §7.3.2 arm is {value:.2f}; "
            f"Table I rounds it to {report:.1f}"
        )
    return f"DIFFERS by {value - report:+.3g}"


def _fine_final(model, x0, U, h) -> np.ndarray:
    """Final state of the inputs ``U`` (each held ``h``) through 50 RK4 steps per interval."""
    from ..plant import Plant

    plant = Plant(model, x0, dt=h, substeps=50)
    return plant.step(U)


def _open_loop(model, say) -> list[list[str]]:
    from ..lagrangian import LagrangianArm
    from ..ocp import make_ocp
    from ..sqp import SQPOptions, SQPSolver

    rows = []
    solve = {}
    for problem in ("terminal-constraint", "terminal-penalty"):
        for integ in ("heun", "rk4"):
            for h, N in ((0.05, 60), (0.1, 30)):
                ocp = make_ocp(problem, model, integrator=integ, h=h, N=N)
                res = SQPSolver(ocp, SQPOptions()).solve()
                err = float(np.linalg.norm(_fine_final(model, ocp.x0, res.U, h) - res.X[-1]))
                solve[problem, integ, h] = (res, err)
        say(f"  OCP {problem}: 4 solves")
    for problem, eq in (("terminal-constraint", "(12)"), ("terminal-penalty", "(16)")):
        ok = all(solve[problem, i, h][0].converged for i in ("heun", "rk4") for h in (0.05, 0.1))
        goal = max(
            float(np.linalg.norm(solve[problem, i, h][0].X[-1] - REPORT_GOAL))
            for i in ("heun", "rk4") for h in (0.05, 0.1)
        )  # fmt: skip
        rows.append([
            f"OCP {eq} reaches the goal (Figs. 2-5)", "yes",
            f"{'yes' if ok else 'NO'}: all 4 converged, max ||x_N - x_g|| = {goal:.1e}",
            "t_f = 3 s, Heun/RK4, h = 0.05/0.10", "agrees",
        ])  # fmt: skip
    e = {(i, h): solve["terminal-penalty", i, h][1] for i in ("heun", "rk4") for h in (0.05, 0.1)}
    ratio = e["heun", 0.05] / e["rk4", 0.05]
    comparable = e["heun", 0.05] <= 10 * e["rk4", 0.1]
    rows.append([
        "RK4 more accurate than Heun; Heun comparable at the smaller step", "qualitative",
        f"||plan - fine simulation|| at t_f: Heun {e['heun', 0.1]:.1e} / {e['heun', 0.05]:.1e}, "
        f"RK4 {e['rk4', 0.1]:.1e} / {e['rk4', 0.05]:.1e} (h = 0.10 / 0.05)",
        "OCP (16), fine simulation: 50 RK4 steps per interval",
        f"RK4 is {ratio:.0f}x more accurate at h = 0.05; Heun at h = 0.05 is "
        + ("within 10x of" if comparable else "still worse than 10x")
        + " RK4 at h = 0.10 [here]",
    ])  # fmt: skip
    r = {i: solve["terminal-penalty", i, 0.05][0] for i in ("heun", "rk4")}
    rows.append([
        "Heun's computation time is significantly smaller", "qualitative",
        f"solve Heun {1e3 * r['heun'].timings['total']:.0f} ms ({r['heun'].iterations} it.), "
        f"RK4 {1e3 * r['rk4'].timings['total']:.0f} ms ({r['rk4'].iterations} it.)",
        "OCP (16), h = 0.05",
        f"Heun/RK4 time {r['heun'].timings['total'] / r['rk4'].timings['total']:.2f}: an RK4 "
        "step evaluates the dynamics 4 times, Heun 2, but the QP's share is the same [here]",
    ])  # fmt: skip
    # free-time problems
    ft = {}
    table = LagrangianArm.table_i() if type(model).__name__ == "LagrangianArm" else None
    for problem in ("min-time", "energy-time"):
        variants = {"package": make_ocp(problem, model)}
        variants["no velocity bound"] = make_ocp(
            problem, model, x_lower=np.full(4, -np.inf), x_upper=np.full(4, np.inf)
        )
        variants["Table I c1"] = make_ocp(problem, table or LagrangianArm.table_i())
        for name, ocp in variants.items():
            res = SQPSolver(ocp, SQPOptions()).solve()
            ft[problem, name] = res
        say(f"  OCP {problem}: 3 solves")
    mt = {k: ft["min-time", k] for k in ("package", "no velocity bound", "Table I c1")}
    at_bound = float(np.mean(np.abs(mt["package"].U) > 0.99 * 1000.0))
    rows.append([
        "minimum time t_f of OCP (20)", "1.506 s", f"{mt['package'].t_final:.4f} s "
        f"({mt['package'].status})", "Heun, N = 100, |dq| <= 3 pi/2",
        f"1.506 s is below even the optimum without velocity bounds, "
        f"{mt['no velocity bound'].t_final:.3f} s [here]; with Table I's c1 "
        f"{mt['Table I c1'].t_final:.3f} s [here]; IPOPT from straight-line guesses (t_f 1.5-3 s) "
        "finds 2.2126 s, and from our solution stays there [IPOPT, issue 8]",
    ])  # fmt: skip
    rows.append([
        "OCP (20) inputs mainly at their bounds", "qualitative",
        f"{100 * at_bound:.0f} % of the inputs within 1 % of +-1000 Nm", "as above",
        "agrees (most inputs at a bound)" if at_bound > 0.5 else "DIFFERS",
    ])  # fmt: skip
    et = {k: ft["energy-time", k] for k in ("package", "no velocity bound", "Table I c1")}
    rows.append([
        "t_f of OCP (22)", "2.502 s", f"{et['package'].t_final:.4f} s ({et['package'].status})",
        "Heun, N = 100, R = I, w_T = 1e6",
        f"Table I's c1: {et['Table I c1'].t_final:.3f} s, no velocity bound "
        f"{et['no velocity bound'].t_final:.3f} s [here]; IPOPT: 4.556 s (physical c1), "
        "4.936 s (Table I c1); with the energy sum multiplied by h 2.780 s / 2.984 s "
        "[IPOPT, issue 8]: the report's 2.502 s fits none of these readings",
    ])  # fmt: skip
    u22 = np.abs(et["package"].U)
    rows.append([
        "OCP (22) inputs stay around the origin", "qualitative",
        f"median |u| {np.median(u22):.0f} Nm of 1000", "as above",
        "agrees (median below 10 % of the bound)" if np.median(u22) < 100 else "DIFFERS",
    ])  # fmt: skip
    return rows


def _closed_loop(model, say) -> list[list[str]]:
    from ..closed_loop import ClosedLoopConfig, run_closed_loop

    def run(**kw):
        return run_closed_loop(ClosedLoopConfig(**kw), model)

    def ctime(res) -> str:
        return f"{res.convergence_time_s:.1f} s" if res.converged else res.status

    rows = []
    base = {s: run(scenario=s) for s in ("nominal", "mismatch", "noise", "mismatch+noise")}
    say("  closed loop: four scenarios")
    hold = {s: run(scenario=s, apply="hold") for s in ("nominal", "mismatch")}
    six = {
        s: run(scenario=s, h=0.1, sample_time=0.1, substeps=2, max_samples=150)
        for s in ("nominal", "mismatch")
    }
    say("  closed loop: controller variants")
    setting = "Table III: h = 0.05, N = 60, sample 0.1 s (2 inputs), RTI"
    for s, report, ipopt in (("nominal", "8.0 s", "8.2 s"), ("mismatch", "8.1 s", "8.1 s")):
        rows.append([
            f"closed loop {s} converges at", report, ctime(base[s]), setting,
            f"one sample is 0.1 s; independent IPOPT closed loop of this controller {ipopt} "
            f"[IPOPT, issue 8]; first input held 0.1 s {ctime(hold[s])}, 6 s-horizon "
            f"controller (h = 0.1, 2 substeps) {ctime(six[s])} [here]",
        ])  # fmt: skip
    first = run(scenario="noise", converge="first")
    meas = run(scenario="noise", converge="first", stop_on="measured")
    for s in ("noise", "mismatch+noise"):
        r = base[s]
        inside = np.r_[r.errors < r.config.tol, False]
        longest, n = 0, 0
        for flag in inside:
            n = n + 1 if flag else 0
            longest = max(longest, n)
        noise = np.linalg.norm(r.Y - r.X, axis=1)
        rows.append([
            f"closed loop {s}: does not converge in 150 samples", "yes",
            f"{r.status} after {r.samples_run} samples", f"{setting}, noise std 1e-3",
            f"true error first below 1e-3 at {r.summary()['first_below_tol_s']['true']:.1f} s, "
            f"longest stretch inside {longest} samples < 10 (the 1 s staying rule) [here]; "
            + (
                f"a first-crossing rule would stop at {ctime(first)} (true state) or "
                f"{ctime(meas)} (measured) [here]"
                if s == "noise"
                else "same noise sequence as the noise run"
            ),
        ])  # fmt: skip
        rows.append([
            f"closed loop {s}: final error", "about 2e-3",
            f"true {r.final_error:.1e}, measured {r.final_measured_error:.1e}; median of the "
            f"last 30 samples true {np.median(r.errors[-30:]):.1e}, measured "
            f"{np.median(r.measured_errors[-30:]):.1e}", f"{setting}, noise std 1e-3",
            f"the measurement noise alone has median norm {np.median(noise):.1e} "
            "(4 components of std 1e-3) [here]",
        ])  # fmt: skip
    var = run(scenario="noise", noise_std=float(np.sqrt(1e-3)))
    rows.append([
        "noise of variance 1e-3", "1e-3", "read as standard deviation 1e-3",
        "noise scenarios",
        f"with std = sqrt(1e-3) the true error settles near "
        f"{np.median(var.errors[-20:]):.2f} (median of the last 20 of {var.samples_run} "
        "samples), far from the report's 2e-3 [here]",
    ])  # fmt: skip
    return rows


REPORT_GOAL = np.array([np.pi / 2, 0.0, 0.0, 0.0])


def reproduction_rows(quick: bool = False, say: Callable[[str], None] = lambda _: None) -> list:
    """Every row of the table: ``[claim, report, arm_sqp, setting, evidence]``."""
    from ..arm import Arm
    from ..lagrangian import LagrangianArm

    model = LagrangianArm.exact() if quick else Arm.from_urdf()
    say("Table I")
    rows = _table_i(model)
    say("open loop")
    rows += _open_loop(model, say)
    say("closed loop")
    rows += _closed_loop(model, say)
    return rows


def markdown(rows: list) -> str:
    """The rows as a Markdown table (``|`` inside cells escaped)."""

    def line(cells) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(HEADER), line(["---"] * len(HEADER)), *map(line, rows)]) + "\n"


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp reproduce``; 0 when every row was computed."""
    from .. import cli

    t0 = time.perf_counter()
    out = Path(args.out)
    try:  # before a minute of computing
        out.parent.mkdir(parents=True, exist_ok=True)
        out.touch()
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write there ({exc.strerror})") from None

    def say(text: str) -> None:
        if not args.json:
            print(text, flush=True)

    rows = reproduction_rows(args.quick, say)
    text = markdown(rows)
    mode = "quick mode: closed-form model" if args.quick else "Pinocchio on the packaged URDF"
    out.write_text(
        f"<!-- generated by `arm-sqp reproduce{' --quick' if args.quick else ''}` ({mode}) -->\n"
        + text,
        encoding="utf-8",
    )
    if args.json:
        print(json_line({"rows": [dict(zip(HEADER, r, strict=True)) for r in rows],
                         "out": str(out), "wall_time_s": time.perf_counter() - t0}))  # fmt: skip
    else:
        print()
        print(text)
        print(f"wrote {out} ({len(rows)} rows, {time.perf_counter() - t0:.0f} s)")
    return cli.EXIT_OK
