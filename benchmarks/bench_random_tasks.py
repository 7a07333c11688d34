"""The SQP against CasADi + IPOPT on random start/goal tasks, in the same run.

Run ``python benchmarks/bench_random_tasks.py`` (``--help`` for the options)::

    python benchmarks/bench_random_tasks.py --seed 1 --tasks 200 --problems 12,16,20,22
    python benchmarks/bench_random_tasks.py --arm ur5 --seed 1 --tasks 50 --problems 16

Tasks.  Two-link arm (the packaged URDF through Pinocchio; IPOPT on the report's closed form
with the exact parameters, ``tests/casadi_peer.py``): start and goal joint positions uniform in
[-3, 3]^2 rad, at rest; a goal that the torque bounds cannot hold is drawn again.  UR5
(example-robot-data; IPOPT on the same URDF through adam-robotics, ``tests/casadi_urdf_peer.py``):
start uniform in [-pi/2, pi/2]^6 rad, goal the start moved by up to 0.5 rad per joint (the
CLI's default goal step), clipped into the limits, holdable; the README's UR5 discretisation
N = 20, h = 0.1 s.  Problems: (12) and (16) RK4 N = 60 h = 0.05 s, (20) and (22) Heun N = 100,
every other setting the report's default.  IPOPT starts from the straight line with gravity
compensation (``t_f`` = 3 s); the SQP from its default guess (``SQPOptions.initial_guess``
``"auto"``: the PD rollout along that line, and for (22) also the swings through the low
poses, screened, :mod:`arm_sqp.sqp.multistart`; ``--sqp-option initial_guess='"rollout"'``
for the rollout alone).  IPOPT uses ``bound_relax_factor = 0`` so that both solve
the same problem.

Per problem it prints: tasks; IPOPT successes; SQP ``converged``; SQP not converged where
IPOPT succeeded; the SQP value equal to IPOPT's within 1e-6 (relative), better by more than
that, worse (listed with both values); SQP ``infeasible`` where IPOPT succeeded; median solve
times (SQP ``timings["total"]``, IPOPT the ``solver(...)`` call) and their ratio.  The value is
``t_f`` for (20) and the objective otherwise.  ``--json FILE`` writes every task's numbers;
``--only 32,65`` solves only those tasks of the seed's sequence (numbered as in a full run).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from arm_sqp import Arm  # noqa: E402
from arm_sqp.errors import ProblemError  # noqa: E402
from arm_sqp.ocp import make_ocp  # noqa: E402
from arm_sqp.sqp import SQPOptions, SQPSolver  # noqa: E402

# problem label -> (OCP name, integrator, N, h or None for free time)
PROBLEMS = {
    "12": ("terminal-constraint", "rk4", 60, 0.05),
    "16": ("terminal-penalty", "rk4", 60, 0.05),
    "20": ("min-time", "heun", 100, None),
    "22": ("energy-time", "heun", 100, None),
}
UR5_GRID = (20, 0.1)  # N, h [s] of the UR5 rows
MATCH_TOL = 1e-6  # relative objective difference counted as equal
IPOPT_OPTIONS = {"bound_relax_factor": 0.0}


@dataclass
class TaskResult:
    """One task solved by both: SQP status, value and time; IPOPT's."""

    problem: str
    task: int
    q0: list
    q_goal: list
    sqp_status: str
    sqp_value: float
    sqp_iterations: int
    sqp_time_s: float
    ipopt_status: str
    ipopt_success: bool
    ipopt_value: float
    ipopt_time_s: float

    @property
    def rel_diff(self) -> float:
        """``(SQP - IPOPT) / |IPOPT|``; negative when the SQP found the lower value."""
        return (self.sqp_value - self.ipopt_value) / max(abs(self.ipopt_value), 1e-12)


def _holdable(arm, kind: str, x0, xg) -> bool:
    try:
        make_ocp(kind, arm, x0=x0, x_goal=xg)
    except ProblemError:
        return False
    return True


def random_tasks(arm, robot: str, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` start/goal states at rest (see the module docstring), reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    nq = arm.nq
    tasks = []
    while len(tasks) < n:
        if robot == "two-link":
            q0, qg = rng.uniform(-3, 3, nq), rng.uniform(-3, 3, nq)
        else:
            q0 = rng.uniform(-np.pi / 2, np.pi / 2, nq)
            qg = np.clip(q0 + rng.uniform(-0.5, 0.5, nq), arm.position_lower, arm.position_upper)
        x0, xg = np.concatenate([q0, np.zeros(nq)]), np.concatenate([qg, np.zeros(nq)])
        if _holdable(arm, "terminal-constraint", x0, xg):
            tasks.append((x0, xg))
    return tasks


def _peer(robot: str, arm, kind: str, integrator: str, N: int, h: float | None):
    if robot == "two-link":
        from casadi_peer import EXACT_PARAMS, CasadiOCP

        u_ref = "gravity" if kind in ("terminal-constraint", "terminal-penalty") else None
        peer = CasadiOCP(
            kind,
            integrator=integrator,
            N=N,
            h=0.05 if h is None else h,
            params=EXACT_PARAMS,
            ipopt_options=IPOPT_OPTIONS,
            u_ref=u_ref,
        )
        return lambda x0, xg: peer.solve(x0, x_goal=xg, tf_init=3.0)
    from arm_sqp.model.robots import robot_urdf
    from casadi_urdf_peer import UrdfOCP

    rest = np.zeros(arm.nx)
    ocp = make_ocp(kind, arm, N=N, h=h, x0=rest, x_goal=rest)  # for its bounds
    peer = UrdfOCP(
        kind,
        robot_urdf(robot),
        list(arm.model.names[1:]),
        N=N,
        h=h,
        x_lower=ocp.x_lower,
        x_upper=ocp.x_upper,
        u_lower=ocp.u_lower,
        u_upper=ocp.u_upper,
        tol=1e-8,  # at 1e-10 IPOPT ends "search direction too small" on most UR5 tasks
        ipopt_options=IPOPT_OPTIONS,
    )
    return peer.solve


def run_problem(
    robot: str,
    arm,
    label: str,
    tasks,
    options: SQPOptions | None = None,
    progress=None,
    indices: list[int] | None = None,
) -> list[TaskResult]:
    """Solve every task of problem ``label`` with the SQP and with IPOPT; ``indices`` are
    the tasks' numbers in the seed's sequence (default ``0, 1, ...``)."""
    kind, integrator, N, h = PROBLEMS[label]
    if robot != "two-link":
        N, h = UR5_GRID
    ipopt = _peer(robot, arm, kind, integrator, N, h)
    nq = arm.nq
    out = []
    indices = range(len(tasks)) if indices is None else indices
    for i, (x0, xg) in zip(indices, tasks, strict=True):
        kw = dict(integrator=integrator, N=N, x0=x0, x_goal=xg)
        if h is not None:
            kw["h"] = h
        ocp = make_ocp(kind, arm, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = SQPSolver(ocp, options).solve()
        peer = ipopt(x0, xg)
        free = kind == "min-time"
        row = TaskResult(
            problem=label,
            task=i,
            q0=x0[:nq].tolist(),
            q_goal=xg[:nq].tolist(),
            sqp_status=res.status,
            sqp_value=res.t_final if free else res.objective,
            sqp_iterations=res.iterations,
            sqp_time_s=res.timings["total"],
            ipopt_status=peer.status,
            ipopt_success=peer.success,
            ipopt_value=float(peer.t_final if free else peer.objective),
            ipopt_time_s=peer.solve_time_s,
        )
        out.append(row)
        if progress is not None:
            progress(row)
    return out


def summarise(rows: list[TaskResult]) -> dict:
    """The table's counts and medians for one problem."""
    ok = [r for r in rows if r.ipopt_success]
    conv = [r for r in rows if r.sqp_status == "converged"]
    both = [r for r in ok if r.sqp_status == "converged"]
    worse = [r for r in both if r.rel_diff > MATCH_TOL]
    t_sqp = float(np.median([r.sqp_time_s for r in rows]))
    t_ip = float(np.median([r.ipopt_time_s for r in rows]))
    return dict(
        tasks=len(rows),
        ipopt_success=len(ok),
        sqp_converged=len(conv),
        sqp_not_converged_where_ipopt=len(ok) - len(both),
        equal=sum(abs(r.rel_diff) <= MATCH_TOL for r in both),
        better=sum(r.rel_diff < -MATCH_TOL for r in both),
        worse=len(worse),
        match_or_better_fraction=(len(both) - len(worse)) / max(len(ok), 1),
        infeasible_where_ipopt=sum(r.sqp_status == "infeasible" for r in ok),
        median_sqp_s=t_sqp,
        median_ipopt_s=t_ip,
        ratio=t_sqp / t_ip,
        worse_tasks=[r.task for r in worse],
        failed_tasks=[r.task for r in ok if r.sqp_status != "converged"],
    )


def print_table(robot: str, results: dict[str, list[TaskResult]]) -> None:
    head = (
        f"{'problem':<8}{'tasks':>6}{'ipopt ok':>9}{'sqp conv':>9}{'not conv*':>10}"
        f"{'= 1e-6':>8}{'better':>7}{'worse':>6}{'match%':>8}{'infeas*':>8}"
        f"{'sqp [s]':>9}{'ipopt [s]':>10}{'ratio':>7}"
    )
    print(f"\n{robot}: SQP against IPOPT (* = where IPOPT succeeded; times are medians)")
    print(head)
    print("-" * len(head))
    for label, rows in results.items():
        s = summarise(rows)
        print(
            f"({label}){'':<4}{s['tasks']:>6}{s['ipopt_success']:>9}{s['sqp_converged']:>9}"
            f"{s['sqp_not_converged_where_ipopt']:>10}{s['equal']:>8}{s['better']:>7}"
            f"{s['worse']:>6}{100 * s['match_or_better_fraction']:>7.1f}%"
            f"{s['infeasible_where_ipopt']:>8}{s['median_sqp_s']:>9.3f}"
            f"{s['median_ipopt_s']:>10.3f}{s['ratio']:>7.2f}"
        )
    for label, rows in results.items():
        for r in rows:
            bad = r.ipopt_success and (r.sqp_status != "converged" or r.rel_diff > MATCH_TOL)
            if bad:
                print(
                    f"  ({label}) task {r.task}: q0 {np.round(r.q0, 3).tolist()} goal "
                    f"{np.round(r.q_goal, 3).tolist()}: SQP {r.sqp_status} {r.sqp_value:.9g}, "
                    f"IPOPT {r.ipopt_status} {r.ipopt_value:.9g} (rel {r.rel_diff:+.2e})"
                )


IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")  # CasADi's "success"


def rows_from_log(path: str, robot: str, seed: int) -> dict[str, list[TaskResult]]:
    """Rows back from the per-task lines of a ``--verbose`` run (e.g. one stopped early):
    the start and goal are drawn again from ``seed``; values have nine digits."""
    parsed: dict[str, list] = {}
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if len(parts) < 12 or not parts[0].startswith("(") or parts[2] != "sqp":
            continue
        label, task = parts[0].strip("()"), int(parts[1])
        sqp_status, sqp_value, sqp_t = parts[3], float(parts[4]), float(parts[5].rstrip("s"))
        ip_status, ip_value, ip_t = parts[8], float(parts[9]), float(parts[10].rstrip("s"))
        parsed.setdefault(label, []).append(
            (task, sqp_status, sqp_value, sqp_t, ip_status, ip_value, ip_t)
        )
    if not parsed:
        return {}
    arm = load_arm(robot)
    n = 1 + max(r[0] for rows in parsed.values() for r in rows)
    tasks = random_tasks(arm, robot, n, seed)
    out = {}
    for label, rows in parsed.items():
        out[label] = [
            TaskResult(
                problem=label,
                task=t,
                q0=tasks[t][0][: arm.nq].tolist(),
                q_goal=tasks[t][1][: arm.nq].tolist(),
                sqp_status=st,
                sqp_value=v,
                sqp_iterations=-1,
                sqp_time_s=ts,
                ipopt_status=ist,
                ipopt_success=ist in IPOPT_SUCCESS,
                ipopt_value=iv,
                ipopt_time_s=it,
            )
            for t, st, v, ts, ist, iv, it in rows
        ]
    return out


def load_arm(robot: str):
    if robot == "two-link":
        return Arm.from_urdf()
    from arm_sqp.model.robots import load_robot

    return load_robot(robot)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="task seed (default 1)")
    parser.add_argument("--tasks", type=int, default=20, help="tasks per problem (default 20)")
    parser.add_argument(
        "--problems", default="12,16,20,22", help="comma-separated labels of 12, 16, 20, 22"
    )
    parser.add_argument(
        "--only",
        metavar="I,J,...",
        help="solve only these tasks (numbers in the seed's sequence, from 0; --tasks ignored)",
    )
    parser.add_argument("--arm", choices=("two-link", "ur5"), default="two-link")
    parser.add_argument("--qp-solver", default="osqp", help="SQP's QP backend (default osqp)")
    parser.add_argument(
        "--sqp-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an SQPOptions field for the SQP runs, e.g. terminal_continuation=1e4 (repeatable)",
    )
    parser.add_argument("--json", metavar="FILE", help="write every task's numbers as JSON")
    parser.add_argument(
        "--from-log",
        metavar="FILE",
        help="print the table of the per-task lines of an earlier --verbose run (with the same "
        "--arm and --seed) instead of solving",
    )
    parser.add_argument("--verbose", action="store_true", help="one line per task")
    args = parser.parse_args(argv)
    labels = [p.strip().strip("()") for p in args.problems.split(",") if p.strip()]
    unknown = [p for p in labels if p not in PROBLEMS]
    ur5_wrong = args.arm == "ur5" and set(labels) - {"12", "16"} and not args.from_log
    if unknown or ur5_wrong:
        parser.error(f"problems must be among {list(PROBLEMS)} (UR5: 12, 16), got {labels}")
    if args.from_log:
        results = rows_from_log(args.from_log, args.arm, args.seed)
        print(f"arm {args.arm}, seed {args.seed}, from {args.from_log}")
        print_table(args.arm, results)
        return
    arm = load_arm(args.arm)
    if args.only:
        try:
            indices = sorted({int(i) for i in args.only.split(",") if i.strip()})
        except ValueError:
            indices = []
        if not indices or indices[0] < 0:
            parser.error(f"--only takes task numbers >= 0, got {args.only!r}")
        drawn = random_tasks(arm, args.arm, indices[-1] + 1, args.seed)
        tasks = [drawn[i] for i in indices]
    else:
        tasks = random_tasks(arm, args.arm, args.tasks, args.seed)
        indices = list(range(len(tasks)))
    extra = {}
    for item in args.sqp_option:
        key, _, text = item.partition("=")
        extra[key.strip()] = ast.literal_eval(text.strip())
    options = SQPOptions(qp_solver=args.qp_solver, **extra)
    print(
        f"arm {args.arm}, seed {args.seed}, {len(tasks)} tasks, QP backend {args.qp_solver}"
        + (f", SQP options {extra}" if extra else "")
    )

    def progress(r: TaskResult) -> None:
        if args.verbose:
            print(
                f"  ({r.problem}) {r.task:3d} sqp {r.sqp_status:<18} {r.sqp_value:.9g} "
                f"{r.sqp_time_s:.3f}s | ipopt {r.ipopt_status:<24} {r.ipopt_value:.9g} "
                f"{r.ipopt_time_s:.3f}s | {r.rel_diff:+.1e}",
                flush=True,
            )

    t0 = time.perf_counter()
    results = {}
    for label in labels:
        results[label] = run_problem(args.arm, arm, label, tasks, options, progress, indices)
    print_table(args.arm, results)
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    if args.json:
        payload = dict(
            arm=args.arm,
            seed=args.seed,
            tasks=args.tasks,
            summary={k: summarise(v) for k, v in results.items()},
            rows={k: [asdict(r) for r in v] for k, v in results.items()},
        )
        Path(args.json).write_text(json.dumps(payload, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
