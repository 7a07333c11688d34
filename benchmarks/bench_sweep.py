"""Sweep engine throughput: runs per second with 1 and 2 Dask workers, the engine's per-run
overhead against a plain Python loop over the same runs, and the time of 1,000 runs.

Run ``python benchmarks/bench_sweep.py`` (about 3 minutes; ``--quick`` for a short check,
``--runs R`` runs per measurement, ``--big B`` for the large sweep, ``--json FILE``).

The runs are short closed loops of the closed-form arm (mismatch+noise scenario, N = 10
intervals of 0.2 s, 15 samples, noise seeds drawn, ``mismatch.scale`` on a grid of 1.1 and
1.15): about 50 ms of CPU each, so that the engine's own cost shows and 1,000 runs fit in a
few minutes.  (With ``mismatch.scale = 0.9`` this short-horizon problem needs ~150 SQP
iterations for the first plan and a run costs ~0.7 s.)
Measured in the same run:

1. plain loop: the runs one after the other in this process through the same function the
   workers call (:func:`arm_sqp.sweep.runner.execute`), once with one cache (controllers
   reused as on a worker) and once with a fresh cache per run (a controller built per run);
2. the sweep engine (:func:`arm_sqp.sweep.run_sweep`) on the embedded ``LocalCluster``
   (:func:`arm_sqp.sweep.engine.local_cluster`) with 1 and with 2 worker processes, started
   and warmed up (imports, one run per worker) before the clock starts; start-up is reported
   apart;
3. ``--big`` runs (default 1,000) on 2 workers.

Per-run overhead = (1-worker engine time - plain loop time) / runs; also printed: the worker
time per run spent outside the runs (engine time minus the runs' own ``wall_s``), which load on
the machine disturbs less.  The machine is shared with
other jobs: the load average is printed, and the ratios are what to read.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from arm_sqp.sweep import SweepSpec, prepare_sweep, run_sweep
from arm_sqp.sweep.engine import local_cluster
from arm_sqp.sweep.runner import WorkerCache, execute

BASE = {
    "scenario": "mismatch+noise",
    "N": 10,
    "h": 0.2,
    "sample_time": 0.2,
    "max_samples": 15,
}


def spec(runs: int) -> SweepSpec:
    """``runs`` runs: two mismatch values x ``runs // 2`` noise seeds."""
    return SweepSpec(
        params={"mismatch.scale": "grid(1.1, 1.15)", "seed": "integers(0, 1000000)"},
        base=dict(BASE),
        runs=max(1, runs // 2),
        model="closed-form",
    )


def plain_loop(prepared, reuse: bool) -> float:
    cache = WorkerCache()
    t0 = time.perf_counter()
    for r in prepared.plan:
        execute(prepared.task(r.run), cache if reuse else WorkerCache())
    return time.perf_counter() - t0


def _warm(task) -> None:
    execute(task, WorkerCache())  # imports and first-call costs, as before the plain loop


def engine(prepared, workers: int, root: Path) -> tuple[float, float, float]:
    """``(start-up s, run time s, time inside the runs s)``: a LocalCluster of ``workers``
    processes is started and warmed up (imports, one run each), then the sweep runs on it."""
    from distributed import Client

    out = root / f"w{workers}-{len(prepared.plan)}"
    t0 = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster) as client:
        client.run(_warm, prepared.task(0))
        t1 = time.perf_counter()
        done = run_sweep(prepared, out, scheduler=cluster.scheduler_address, progress=None)
        t2 = time.perf_counter()
    shutil.rmtree(out)
    return t1 - t0, t2 - t1, float(done.table["wall_s"].sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=60, help="runs per measurement (default 60)")
    ap.add_argument("--big", type=int, default=1000, help="runs of the large sweep (1000)")
    ap.add_argument("--quick", action="store_true", help="20 runs, large sweep of 100")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = ap.parse_args()
    if args.quick:
        args.runs, args.big = 20, 100
    print(f"python {platform.python_version()}, {os.cpu_count()} CPUs, load {os.getloadavg()}")
    prepared = prepare_sweep(spec(args.runs))
    n = len(prepared.plan)
    execute(prepared.task(0), WorkerCache())  # imports, first-call costs
    loop_reuse = plain_loop(prepared, reuse=True)
    loop_fresh = plain_loop(prepared, reuse=False)
    res: dict = {"runs": n, "load_before": os.getloadavg()}
    res["plain_loop_s_per_run"] = loop_reuse / n
    res["plain_loop_fresh_controller_s_per_run"] = loop_fresh / n
    print(f"plain loop, {n} runs: {loop_reuse / n * 1e3:.1f} ms/run with controllers reused, "
          f"{loop_fresh / n * 1e3:.1f} ms/run building one per run")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for w in (1, 2):
            start, run_s, inside = engine(prepared, w, root)
            res[f"workers_{w}"] = {"startup_s": start, "run_s": run_s, "runs_per_s": n / run_s}
            res[f"workers_{w}"]["outside_runs_ms_per_run"] = (run_s * w - inside) / n * 1e3
            print(f"{w} worker(s): start-up {start:.1f} s, {n} runs in {run_s:.1f} s = "
                  f"{n / run_s:.2f} runs/s")  # fmt: skip
        w1, w2 = res["workers_1"], res["workers_2"]
        res["speedup_2_over_1"] = w2["runs_per_s"] / w1["runs_per_s"]
        res["engine_overhead_ms_per_run"] = (w1["run_s"] - loop_reuse) / n * 1e3
        print(f"2 workers / 1 worker: {res['speedup_2_over_1']:.2f}x (aim >= 1.7x)")
        over = res["engine_overhead_ms_per_run"]
        share = over / (loop_reuse / n * 1e3) * 100
        print(f"engine overhead vs the plain loop: {over:.1f} ms per run ({share:.0f} %)")
        outside = w1["outside_runs_ms_per_run"]
        print(f"1 worker: {outside:.1f} ms per run of worker time outside the runs themselves")
        big = prepare_sweep(spec(args.big))
        start, run_s, _ = engine(big, 2, root)
        res["big"] = {"runs": len(big.plan), "run_s": run_s, "startup_s": start}
        print(f"{len(big.plan)} runs on 2 workers: {run_s:.1f} s (+ start-up {start:.1f} s), "
              f"{len(big.plan) / run_s:.2f} runs/s")  # fmt: skip
    res["load_after"] = os.getloadavg()
    print(f"load average after: {res['load_after']}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
