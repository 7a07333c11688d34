"""``arm-sqp sweep``: Monte-Carlo sweeps of closed loops on Dask (see :mod:`arm_sqp.sweep`).

A spec file (TOML, YAML or JSON) and/or options give the sweep; the table (Parquet and CSV),
``sweep.json``, the summary and the figures land in ``--out``.  ``--run ID`` reruns one
planned run alone, in this process, with its closed-loop figures.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from ..errors import InputError

EPILOG = """\
spec file (TOML; YAML and JSON take the same keys):
  runs = 200                 # runs per grid point (random draws)
  seed = 0                   # fixes the plan
  model = "pinocchio"        # or "closed-form"; robot = "ur5" or urdf = "arm.urdf"
  [base]                     # ClosedLoopConfig fields fixed for every run
  scenario = "mismatch+noise"
  [params]                   # swept inputs
  "mismatch.scale" = "uniform(0.8, 1.2)"
  seed = "integers(0, 1000000)"
  "x0[0]" = "linspace(-5.5, -4.5, 3)"

distributions: uniform(lo,hi) loguniform(lo,hi) normal(mean,std) integers(lo,hi)
  choice(v,...) grid(v,...) linspace(lo,hi,n); a plain value is fixed.
inputs: ClosedLoopConfig fields (noise_std, seed, N, Q, R, P, ...), x0[i], x_goal[i],
  rti.<field>; mismatch.scale, mismatch.b1..b5 (closed form), mismatch.scale.<link>,
  mismatch.mass.<link>, mismatch.inertia.<link>, mismatch.armature.<joint> (URDF).

examples:
  arm-sqp sweep --param "mismatch.scale=uniform(0.8,1.2)" --param "seed=integers(0,1000000)" \\
      --set scenario=mismatch+noise --runs 200 --workers 2 --out sweep_out
  arm-sqp sweep spec.toml --scheduler tcp://10.0.0.5:8786
  arm-sqp sweep sweep_out/sweep.json --resume --out sweep_out
  arm-sqp sweep sweep_out/sweep.json --run 17 --plot sweep_out/run-17
"""


def _cli():
    from . import args as cli

    return cli


def _assignment(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def add_parser(subparsers) -> None:
    """Add ``sweep`` to the ``arm-sqp`` sub-parsers."""
    from ..model.robots import robot_names
    from ..sweep.spec import MODEL_KINDS, RANDOM_RUNS, SweepSpec
    from ..sweep.summary import WORST_SHOWN
    from .solve_options import integer

    default_of = _cli().default_of
    p = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo sweep of closed loops (model error, noise, starts, ...) on Dask",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Run many closed loops (RTI NMPC against a simulated plant) over grids and\n"
            "distributions of their inputs, on an embedded Dask LocalCluster or an existing\n"
            "cluster.  Writes runs.parquet, runs.csv, sweep.json, summary.json and figures\n"
            "into --out; prints the summary with a command to rerun each worst case.\n"
            "Needs the sweep extra: pip install 'arm-sqp[sweep]'.\n\n"
            "Exit code: 0 when the sweep finished (whatever its runs did, unless every run\n"
            "raised: then 1), 2 for bad input; with --run, 0 when that loop converged and 1\n"
            "when not."
        ),
        epilog=EPILOG,
    )
    p.add_argument("spec", nargs="?", help="spec file (.toml, .yaml, .json or a sweep.json)")
    what = p.add_argument_group("what to sweep")
    what.add_argument(
        "--param",
        action="append",
        type=_assignment,
        default=[],
        metavar="NAME=DIST",
        help="a swept input, e.g. 'mismatch.scale=uniform(0.8,1.2)' (repeatable)",
    )
    what.add_argument(
        "--set",
        action="append",
        type=_assignment,
        default=[],
        metavar="FIELD=VALUE",
        help="a ClosedLoopConfig field for every run, e.g. scenario=noise, x0=-5,-4,0,0",
    )
    what.add_argument(
        "--runs",
        type=integer,
        metavar="N",
        help=f"runs per grid point (default {RANDOM_RUNS} with a random input, else 1)",
    )
    what.add_argument(
        "--seed", type=integer, metavar="S",
        help=f"seed of the plan (default {default_of(SweepSpec, 'seed')})",
    )  # fmt: skip
    what.add_argument(
        "--model",
        choices=MODEL_KINDS,
        help=f"the arm (default {default_of(SweepSpec, 'model')}): pinocchio, its URDF through "
        "Pinocchio (the controller runs its generated C unless --set dynamics=interpreted), "
        "or closed-form, the report's eq. 8",
    )
    arm = what.add_mutually_exclusive_group()
    arm.add_argument(
        "--robot", metavar="NAME", help="example-robot-data arm: " + ", ".join(robot_names())
    )
    arm.add_argument("--urdf", metavar="PATH", help="URDF file (default the packaged arm)")
    eng = p.add_argument_group("engine")
    eng.add_argument(
        "--workers",
        type=integer,
        metavar="K",
        help="worker processes of the embedded LocalCluster (default and at most: the CPU "
        "count; at most one per run)",
    )
    where = eng.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="existing Dask scheduler")
    where.add_argument("--scheduler-file", metavar="FILE", help="its scheduler file")
    out = p.add_argument_group("output")
    out.add_argument(
        "--out", default="sweep_out", metavar="DIR", help="output folder (default sweep_out)"
    )
    out.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    out.add_argument(
        "--worst",
        type=integer,
        default=WORST_SHOWN,
        metavar="K",
        help=f"worst runs shown (default {WORST_SHOWN})",
    )
    out.add_argument("--no-progress", action="store_true", help="no progress bar")
    out.add_argument("--json", action="store_true", help="last stdout line: summary as JSON")
    one = p.add_argument_group("one run")
    one.add_argument("--run", type=integer, metavar="ID", help="rerun planned run ID alone")
    one.add_argument("--plot", metavar="DIR", help="with --run: its closed-loop figures")
    p.set_defaults(func=run)


def _value(text: str):
    from ..sweep.distributions import parse_distribution

    parts = [t for t in text.split(",")]
    if len(parts) > 1 and "(" not in text:
        return [parse_distribution(t) for t in parts]
    return parse_distribution(text)


def load_spec(args: argparse.Namespace):
    """The :class:`~arm_sqp.sweep.SweepSpec` of the file and options (options win)."""
    from ..sweep.spec import read_spec_file, spec_from_dict

    data: dict = {}
    if args.spec:
        data = read_spec_file(args.spec)
        if isinstance(data, dict) and "fingerprint" in data and "spec" in data:
            data = data["spec"]  # a sweep.json written by an earlier sweep
    if not isinstance(data, dict):
        raise InputError(f"spec file {args.spec} must hold a table of keys")
    params = dict(data.get("params") or {})
    params.update({k: v for k, v in args.param})
    base = dict(data.get("base") or {})
    base.update({k: _value(v) for k, v in args.set})
    return spec_from_dict(
        {**data, "params": params, "base": base},
        runs=args.runs,
        seed=args.seed,
        model=args.model,
        robot=args.robot,
        urdf=args.urdf,
    )


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp sweep``."""
    from ..sweep import format_summary, prepare_sweep, require_sweep_extra, summarize
    from .report import json_line

    cli = _cli()
    if args.plot and args.run is None:
        raise InputError("--plot draws one run's closed loop: give --run ID too")
    if args.worst < 0:
        raise InputError(f"--worst must be >= 0, got {args.worst}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be a positive integer, got {args.workers}")
    spec = load_spec(args)
    spec.check_plan_size()  # before anything else is imported or loaded
    require_sweep_extra()
    prepared = prepare_sweep(spec)
    if args.run is not None:
        return _one_run(prepared, args)
    from ..sweep.engine import run_sweep
    from ..sweep.figures import write_figures

    talk = sys.stderr if args.json else sys.stdout

    def started(dashboard: str | None, workers: int | None) -> None:
        text = dashboard or "none (the scheduler runs no dashboard; pip install bokeh)"
        print(f"dashboard: {text}", file=talk, flush=True)
        if workers is not None:
            asked = "" if args.workers in (None, workers) else f" (--workers {args.workers} "
            if asked:
                asked += f"capped at the {os.cpu_count() or 1} CPUs and the runs to do)"
            print(f"workers: {workers}{asked}", file=talk, flush=True)

    print(f"sweep of {len(prepared.plan)} runs into {args.out}", file=talk, flush=True)
    try:
        outcome = run_sweep(
            prepared,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            scheduler_file=args.scheduler_file,
            resume=args.resume,
            progress=None if args.no_progress else sys.stderr,
            on_start=started,
        )
    except KeyboardInterrupt:
        print(
            f"arm-sqp: sweep interrupted; finished runs are in {args.out}: continue with --resume",
            file=sys.stderr,
        )
        return cli.EXIT_INTERRUPTED
    out = Path(args.out)
    summary = summarize(outcome.table, out / "sweep.json", worst=args.worst)
    figures, notes = write_figures(outcome.table, out)
    summary["files"] = [str(p) for p in (out / "runs.parquet", out / "runs.csv", *figures)]
    (out / "summary.json").write_text(json.dumps(json.loads(json_line(summary)), indent=1))
    if not args.json:
        print(format_summary(summary))
        for note in notes:
            print(note)
        for path in summary["files"]:
            print(f"wrote {path}")
    else:
        print(json_line(summary))
    errors = outcome.table["error"][outcome.table["status"] == "error"]
    if len(outcome.table) and len(errors) == len(outcome.table):
        common = errors.value_counts().index[0]
        print(
            f"arm-sqp: all {len(errors)} runs raised ({common}): nothing was measured; "
            f"rerun one alone with --run 0 to see why",
            file=sys.stderr,
        )
        return cli.EXIT_FAILED
    return cli.EXIT_OK


def _one_run(prepared, args: argparse.Namespace) -> int:
    """``--run ID``: the planned run alone, in this process; its row (and figures)."""
    from ..sweep import run_alone
    from .closed_loop_outputs import write_closed_loop_plots
    from .report import json_line

    cli = _cli()
    row, res, plant = run_alone(prepared.task(args.run))
    written = []
    if args.plot and res is not None and res.samples_run > 0:
        written = write_closed_loop_plots(res, plant, args.plot)
    if args.json:
        print(json_line({**row, "files": [str(p) for p in written]}))
    else:
        width = max(len(k) for k in row)
        for k, v in row.items():
            print(f"{k.ljust(width)}  {v}")
        for path in written:
            print(f"wrote {path}")
    if row["status"] == "error":
        print(f"arm-sqp: sweep run {args.run} failed: {row['error']}", file=sys.stderr)
    return cli.EXIT_OK if row["converged"] else cli.EXIT_FAILED
