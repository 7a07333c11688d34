"""Sweep engine on Dask: identical tables for 1 and 2 workers, resume after a kill, a killed
worker, controller reuse that does not leak between runs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed")

from arm_sqp.sweep import prepare_sweep, run_sweep  # noqa: E402
from arm_sqp.sweep.runner import WorkerCache, execute  # noqa: E402
from sweep_helpers import QUICK_BASE, assert_same_runs, quick_spec, reference_frame  # noqa: E402


@pytest.fixture(scope="module")
def prepared():
    return prepare_sweep(quick_spec(runs=4))  # 8 runs


@pytest.fixture(scope="module")
def reference(prepared):
    return reference_frame(prepared)


def test_reference_runs_are_real_closed_loops(reference):
    assert len(reference) == 8
    assert set(reference["status"]) <= {"converged", "max_samples"}
    assert (reference["samples_run"] > 0).all()
    assert np.isfinite(reference["final_error_true"]).all()
    # different noise seeds give different loops
    assert reference["final_error_true"].nunique() == 8


def test_a_run_is_the_same_first_or_after_others(prepared):
    """A reused controller is reset: the row does not depend on what ran before."""
    task = prepared.task(5)
    alone = execute(task, WorkerCache())
    cache = WorkerCache()
    for r in (4, 0, 6, 1):  # same controller key as run 5 for 4 and 6, another for 0, 1
        execute(prepared.task(r), cache)
    after = execute(task, cache)
    assert cache.reused >= 2  # the controller of run 5 was reused, not rebuilt
    assert_same_runs(pd.DataFrame([alone]), pd.DataFrame([after]))


def test_one_and_two_workers_give_identical_tables(prepared, reference, tmp_path):
    one = run_sweep(prepared, tmp_path / "one", workers=1, progress=None)
    two = run_sweep(prepared, tmp_path / "two", workers=2, progress=None)
    assert one.new_runs == two.new_runs == 8
    assert_same_runs(one.table, two.table)
    assert_same_runs(one.table, reference)
    # the files hold the same table
    assert_same_runs(pd.read_parquet(tmp_path / "two" / "runs.parquet"), two.table)
    csv = pd.read_csv(tmp_path / "two" / "runs.csv", keep_default_na=False, na_values=["nan"])
    assert_same_runs(csv.astype({"error": object}).fillna({"error": ""}), two.table)


def test_resume_after_a_killed_sweep(prepared, reference, tmp_path):
    out = tmp_path / "killed"
    code = "import sys; from arm_sqp.cli import main; sys.exit(main(sys.argv[1:]))"
    args = [
        sys.executable, "-c", code, "sweep", "--model", "closed-form", "--runs", "4",
        "--param", "mismatch.scale=grid(0.9, 1.1)", "--param", "seed=integers(0, 1000)",
        *[a for k, v in QUICK_BASE.items() for a in ("--set", f"{k}={v}")],
        "--workers", "1", "--out", str(out), "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen(
        args, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    csv = out / "runs.csv"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            if csv.exists() and len(csv.read_text().splitlines()) >= 4:  # header + 3 runs
                break
            time.sleep(0.05)
        else:
            pytest.fail("the sweep did not finish 3 runs in 120 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the command and its Dask worker processes
        proc.wait()
    done = len(csv.read_text().splitlines()) - 1
    assert 3 <= done < 8
    resumed = run_sweep(prepared, out, workers=1, resume=True, progress=None)
    assert resumed.new_runs == 8 - done  # finished runs are not redone
    assert sorted(resumed.table["run"]) == list(range(8))  # nor lost, nor doubled
    assert_same_runs(resumed.table, reference)
    lines = csv.read_text().splitlines()
    assert len(lines) == 9


def test_a_killed_worker_loses_no_run(prepared, reference, tmp_path):
    from distributed import Client, LocalCluster

    sched = tmp_path / "scheduler.json"  # an existing cluster, found by its scheduler file
    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            scheduler_kwargs={"scheduler_file": str(sched)},
        ) as cluster,
        Client(cluster) as client,
    ):
        pids = client.run(os.getpid)
        victim = sorted(pids.values())[0]
        killed = []

        def kill_once(row):
            if not killed:
                os.kill(victim, signal.SIGKILL)
                killed.append(row["run"])

        out = run_sweep(
            prepared,
            tmp_path / "kill",
            scheduler_file=str(sched),
            progress=None,
            on_row=kill_once,
        )
        assert killed
        assert victim not in client.run(os.getpid).values()  # it really died
    assert sorted(out.table["run"]) == list(range(8))  # every run exactly once
    assert_same_runs(out.table, reference)
    text = (tmp_path / "kill" / "runs.csv").read_text().splitlines()
    assert len(text) == 9


def test_a_failing_run_is_a_row(tmp_path):
    # x0[0] far outside nothing? the closed-form arm has no position bounds: use a velocity
    # outside the velocity limit, which the controller's OCP refuses
    spec = quick_spec(runs=1, **{"x0[2]": "grid(0.0, 100.0)"})
    prepared = prepare_sweep(spec)
    out = run_sweep(prepared, tmp_path / "fail", workers=1, progress=None)
    bad = out.table.set_index("run").loc[1]
    assert bad["status"] == "error"
    assert "outside the state bounds" in bad["error"]
    assert out.table.set_index("run").loc[0, "status"] != "error"


def test_an_unreachable_scheduler_is_one_line_and_writes_nothing(capsys, tmp_path):
    from cli_helpers import run_main

    out = tmp_path / "nowhere"
    code, _, err = run_main(
        capsys, "sweep", "--model", "closed-form", "--scheduler", "tcp://127.0.0.1:9",
        "--out", str(out), "--no-progress",
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert "cannot reach the Dask scheduler tcp://127.0.0.1:9" in err
    assert not out.exists()
