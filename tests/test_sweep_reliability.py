"""Sweeps that cannot mix, explode or run twice (issue 23, section 1): the plan's size checked
before anything is allocated, a resume that checks the model and the journal, one writer per
output folder, the workers capped, other robots on their own defaults, figures that say when
nothing converged."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pandas as pd
import pytest

from arm_sqp import PACKAGED_URDF
from arm_sqp.errors import InputError
from arm_sqp.limits import DEFAULT_LIMITS, size_limits
from arm_sqp.sweep import SweepSpec, prepare_sweep
from arm_sqp.sweep.distributions import parse_distribution
from cli_helpers import run_main
from sweep_helpers import QUICK_BASE

SETS = [a for k, v in QUICK_BASE.items() for a in ("--set", f"{k}={v}")]


def _refused_quickly(capsys, *argv: str) -> str:
    """Run ``arm-sqp argv``: exit 2, one line on stderr, little memory, quickly once the
    modules are imported (the second call); returns the line."""
    tracemalloc.start()
    try:
        code, _, err = run_main(capsys, *argv)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert peak < 50e6, f"{peak / 1e6:.0f} MB allocated before the refusal"
    t0 = time.perf_counter()
    assert run_main(capsys, *argv)[2] == err
    assert time.perf_counter() - t0 < 3.0  # loose (shared machine); about 0.1 s when quiet
    return err


# -- the plan's size -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("params", "runs", "what"),
    [
        (["mismatch.scale=linspace(0.8,1.2,1e9)"], [],
         "linspace(0.8, 1.2, 1e+09) has 1,000,000,000 points"),
        (["x0[0]=linspace(-5,-4,100000)", "x0[1]=linspace(-5,-4,100000)"], [],
         "10,000,000,000 runs"),
        (["seed=integers(0,5)"], ["--runs", "200000000"], "200,000,000 runs"),
    ],
)  # fmt: skip
def test_a_huge_plan_is_one_line_before_anything_is_allocated(capsys, tmp_path, params, runs, what):
    out = tmp_path / "never"
    args = [a for p in params for a in ("--param", p)]
    err = _refused_quickly(
        capsys, "sweep", "--model", "closed-form", "--set", "scenario=mismatch+noise",
        *args, *runs, "--out", str(out),
    )  # fmt: skip
    assert what in err and f"{DEFAULT_LIMITS.sweep_runs:,}" in err
    assert "ARM_SQP_MAX_SWEEP_RUNS" in err
    assert not out.exists()


def test_a_huge_runs_key_in_a_spec_file_and_a_raised_limit(capsys, tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        'runs = 1000000000000\nmodel = "closed-form"\n[params]\nseed = "integers(0, 9)"\n'
    )
    err = _refused_quickly(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"))
    assert "1,000,000,000,000 runs" in err
    # the limit is the plan's, not the spec's: raised, the same spec plans
    small = SweepSpec(params={"seed": "integers(0, 9)"}, base=dict(QUICK_BASE), runs=30,
                      model="closed-form")  # fmt: skip
    with size_limits(sweep_runs=20), pytest.raises(InputError, match="30 runs"):
        prepare_sweep(small)
    with size_limits(sweep_runs=30):
        assert len(prepare_sweep(small).plan) == 30
    with size_limits(sweep_runs=20), pytest.raises(InputError, match="linspace"):
        parse_distribution("linspace(0, 1, 21)")


def test_terminal_samples_beyond_the_limit_are_one_line(capsys):
    err = _refused_quickly(capsys, "terminal", "--samples", "1000000000")
    assert "--samples 1000000000 has 1,000,000,000 samples" in err and "ARM_SQP_MAX_SAMPLES" in err


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('runs = "many"', "runs must be a positive integer, got 'many'"),
        ("runs = 2.5", "runs must be a positive integer, got 2.5"),
        ("runs = true", "runs must be a positive integer, got True"),
        ('seed = "x"', "seed must be a non-negative integer, got 'x'"),
        ("seed = inf", "seed must be a non-negative integer, got inf"),
        ("seed = -3", "seed must be a non-negative integer, got -3"),
        ('[params]\nseed = "linspace(0, 1, many)"', "linspace(lo, hi, n) needs n >= 1"),
        ('[params]\nseed = "linspace(0, 1, inf)"', "linspace(lo, hi, n) needs n >= 1"),
    ],
)
def test_bad_spec_values_are_one_line(capsys, tmp_path, text, message):
    spec = tmp_path / "s.toml"
    spec.write_text(f'model = "closed-form"\n{text}\n')
    code, _, err = run_main(capsys, "sweep", str(spec), "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1, err
    assert message in err


# -- workers -------------------------------------------------------------------------------------
@pytest.mark.parametrize("workers", ["0", "-2"])
def test_no_workers_is_refused_like_negative(capsys, tmp_path, workers):
    out = tmp_path / "w"
    code, _, err = run_main(
        capsys, "sweep", "--model", "closed-form", "--workers", workers, "--out", str(out)
    )
    assert code == 2 and err.count("\n") == 1
    assert f"--workers must be a positive integer, got {workers}" in err
    assert not out.exists()


def test_worker_count_is_capped_at_the_runs_and_the_cpus():
    import os

    from arm_sqp.sweep.engine import worker_count

    cpus = os.cpu_count() or 1
    assert worker_count(100_000, 3) == min(3, cpus)
    assert worker_count(100_000, 10_000) == cpus
    assert worker_count(1, 10) == 1
    assert worker_count(None, 10_000) == cpus
    assert worker_count(5, 0) == 1
    with pytest.raises(InputError, match="got 0"):
        worker_count(0, 10)


@pytest.mark.slow
def test_many_workers_are_capped_and_said_so(capsys, tmp_path):
    pytest.importorskip("distributed")
    code, out, err = run_main(
        capsys, "sweep", "--model", "closed-form", "--param", "seed=grid(1)", *SETS,
        "--set", "scenario=noise", "--workers", "100000", "--out", str(tmp_path / "o"),
        "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    assert "workers: " in out and "(--workers 100000 capped at the" in out
    assert "Traceback" not in err and "RuntimeError" not in err


# -- the journal and the model on resume ---------------------------------------------------------
@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 3-run sweep of the packaged arm from a URDF file of its own."""
    pytest.importorskip("distributed")
    root = tmp_path_factory.mktemp("finished")
    urdf = root / "arm.urdf"
    urdf.write_text(PACKAGED_URDF.read_text())
    out = root / "out"
    args = [
        "sweep", "--urdf", str(urdf), "--param", "seed=grid(1, 2, 3)", *SETS,
        "--set", "scenario=noise", "--workers", "1", "--out", str(out), "--no-progress",
    ]  # fmt: skip
    from arm_sqp.cli import app

    assert app.main(args) == 0
    return root, args


def _copy(finished, tmp_path):
    """The finished sweep's folder copied to ``tmp_path`` and its command pointed there (the
    URDF stays where it is: its path is part of the spec)."""
    root, args = finished
    shutil.copytree(root / "out", tmp_path / "c" / "out")
    args = [str(tmp_path / "c" / "out") if a == str(root / "out") else a for a in args]
    return tmp_path / "c", args


def test_resume_refuses_a_changed_urdf(finished, tmp_path, capsys):
    d, args = _copy(finished, tmp_path)
    code, _, err = run_main(capsys, *args, "--resume")
    assert code == 0, err  # unchanged: nothing to do, accepted
    urdf = finished[0] / "arm.urdf"
    text = urdf.read_text()
    assert 'mass value="50.0"' in text
    before = (d / "out" / "runs.csv").read_text()
    try:
        urdf.write_text(text.replace('mass value="50.0"', 'mass value="55.0"', 1))
        code, _, err = run_main(capsys, *args, "--resume")
    finally:
        urdf.write_text(text)
    assert code == 2 and err.count("\n") == 1
    assert f"the URDF {urdf} has changed since this sweep started" in err
    assert (d / "out" / "runs.csv").read_text() == before


def test_the_fingerprint_holds_the_robot_package_version(monkeypatch):
    from arm_sqp.sweep import runner

    spec = SweepSpec(params={"seed": "grid(1, 2)"}, robot="ur5")
    arm = runner.ArmSpec("pinocchio", "ur5")
    first = arm.identity()
    assert first["robot_package"] == runner.robot_package_version()
    assert len(first["urdf_sha256"]) == 64
    monkeypatch.setattr(runner, "robot_package_version", lambda: "0.0.0-other")
    assert arm.identity() != first
    assert runner.sweep_fingerprint(spec, first) != runner.sweep_fingerprint(spec, arm.identity())


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda rows: rows + [_cell(rows[0], rows[1], "run", "999")],
         "runs.csv line 5: run 999 is not in this sweep's plan (runs 0..2)"),
        (lambda rows: rows + [_cell(rows[0], rows[1], "run", "-1")],
         "runs.csv line 5: run -1 is not in this sweep's plan (runs 0..2)"),
        (lambda rows: [rows[0], _cell(rows[0], rows[1], "seed", "7"), *rows[2:]],
         "runs.csv line 2: the inputs of run 0 (seed = 7) are not the plan's"),
        (lambda rows: [rows[0], _cell(rows[0], rows[1], "converged", "yes"), *rows[2:]],
         "runs.csv line 2, column converged: 'yes' is not a bool"),
        (lambda rows: [rows[0], _cell(rows[0], rows[1], "final_error_true", "abc"), *rows[2:]],
         "runs.csv line 2, column final_error_true: 'abc' is not a float"),
        (lambda rows: [rows[0], rows[1].rsplit(",", 3)[0], *rows[2:]],
         "runs.csv line 2 has 17 cells where the sweep has 20 columns"),
    ],
)  # fmt: skip
def test_resume_checks_the_journal(finished, tmp_path, capsys, edit, message):
    d, args = _copy(finished, tmp_path)
    csv = d / "out" / "runs.csv"
    rows = csv.read_text().splitlines()
    assert len(rows) == 4
    csv.write_text("\n".join(edit(rows)) + "\n")
    code, _, err = run_main(capsys, *args, "--resume")
    assert code == 2 and err.count("\n") == 1, err
    assert message in err


def _cell(header: str, row: str, column: str, value: str) -> str:
    names, cells = header.split(","), row.split(",")
    cells[names.index(column)] = value
    return ",".join(cells)


def test_resume_drops_a_duplicated_row_and_keeps_the_first(tmp_path):
    """The journal's duplicate-row guard: a run recorded twice is kept once (the first)."""
    from arm_sqp.sweep.table import ResultTable

    types = {"run": "int", "x": "float", "status": "str"}
    meta = {"fingerprint": "abc", "runs": 3}
    t = ResultTable(tmp_path, types, meta, resume=False)
    t.add({"run": 0, "x": 0.1, "status": "converged"})
    t.add({"run": 1, "x": 0.2, "status": "converged"})
    t.close()
    with (tmp_path / "runs.csv").open("a") as f:
        f.write("1,0.7,max_samples\n")  # the same run again, as two writers would leave it
    t2 = ResultTable(tmp_path, types, meta, resume=True)
    assert t2.done == {0, 1} and t2.rows[1]["x"] == 0.2
    df = t2.close()
    assert list(df["run"]) == [0, 1] and list(df["x"]) == [0.1, 0.2]
    assert (tmp_path / "runs.csv").read_text().splitlines()[1:] == [
        "0,0.1,converged",
        "1,0.2,converged",
    ]


def test_a_second_writer_is_refused_with_one_line(finished, tmp_path, capsys):
    from arm_sqp.sweep.table import SweepLock

    d, args = _copy(finished, tmp_path)
    with SweepLock(d / "out"):
        code, _, err = run_main(capsys, *args, "--resume")
        assert code == 2 and err.count("\n") == 1
        assert f"{d / 'out'} is in use by another arm-sqp sweep" in err
        with pytest.raises(InputError, match="in use"):
            SweepLock(d / "out").acquire()
    code, _, err = run_main(capsys, *args, "--resume")  # released: accepted
    assert code == 0, err


@pytest.mark.slow
def test_two_resumes_at_once_run_each_run_once(finished, tmp_path):
    """Two ``--resume`` started together: one runs the missing runs, the other is refused."""
    d, args = _copy(finished, tmp_path)
    csv = d / "out" / "runs.csv"
    lines = csv.read_text().splitlines()
    csv.write_text(lines[0] + "\n")  # every run missing
    code = "import sys; from arm_sqp.cli import main; sys.exit(main(sys.argv[1:]))"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, *args, "--resume"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 2], results
    refused = next(e for c, e in results if c == 2)
    assert refused.count("\n") == 1 and "in use by another arm-sqp sweep" in refused
    rows = csv.read_text().splitlines()[1:]
    assert sorted(int(r.split(",")[0]) for r in rows) == [0, 1, 2]


# -- figures when nothing converges --------------------------------------------------------------
def _table(converged: list[bool]) -> pd.DataFrame:
    """Rows of real closed loops (closed-form arm, a few samples), ``converged`` as given."""
    from arm_sqp.sweep.runner import WorkerCache, execute

    n = len(converged)
    spec = SweepSpec(
        params={"mismatch.scale": f"linspace(0.9, 1.1, {n})"},
        base=dict(QUICK_BASE, scenario="mismatch", max_samples=3),
        model="closed-form",
    )
    prepared = prepare_sweep(spec)
    df = pd.DataFrame([execute(prepared.task(r.run), WorkerCache()) for r in prepared.plan])
    assert not df["converged"].any()  # 3 samples: none converges
    for i, ok in enumerate(converged):  # the converged ones as a longer loop would give
        if ok:
            df.loc[i, ["converged", "convergence_time_s"]] = [True, 1.0 + 0.1 * i]
    return df


def _texts(fig) -> str:
    return " ".join(t.get_text() for ax in fig.axes for t in [*ax.texts, ax.title])


def test_figures_say_that_nothing_converged(tmp_path):
    from arm_sqp.sweep.figures import convergence_histogram, mismatch_scatter, write_figures

    df = _table([False] * 3)
    fig = convergence_histogram(df)
    assert "no run converged" in _texts(fig)
    fig = mismatch_scatter(df)
    for ax in fig.axes:  # no made-up convergence times on a time axis
        assert "time" not in ax.get_ylabel()
    assert "none of the 3 runs converged" in _texts(fig)
    y = np.concatenate([c.get_offsets()[:, 1] for ax in fig.axes for c in ax.collections])
    assert np.allclose(np.sort(y), np.sort(df["final_error_true"].to_numpy(float)))
    paths, _ = write_figures(df, tmp_path)
    assert {p.name for p in paths} >= {"convergence_times.png", "mismatch_vs_time.png"}


def test_mismatch_figure_puts_no_failed_run_on_the_time_axis():
    from arm_sqp.sweep.figures import mismatch_scatter

    df = _table([True, False, True])
    fig = mismatch_scatter(df)
    (ax,) = fig.axes
    times = {round(float(v), 9) for v in df.loc[df["converged"], "convergence_time_s"]}
    data_y = [
        round(float(y), 9)
        for c in ax.collections
        if c.get_offset_transform() == ax.transData and c.get_offsets().size
        for y in c.get_offsets()[:, 1]
    ]
    assert set(data_y) == times  # failed runs are drawn, but not at a time
    (strip,) = ax.child_axes
    assert strip.collections[0].get_offsets()[:, 0].tolist() == [df.loc[1, "mismatch.scale"]]
    assert "not converged (1 run)" in strip.get_title(loc="left")


# -- a plan that cannot run ----------------------------------------------------------------------
def test_a_first_run_that_cannot_run_is_refused_before_the_pool(capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = run_main(
        capsys, "sweep", "--model", "closed-form", "--param", "x0[2]=grid(100.0, 0.0)", *SETS,
        "--out", str(out),
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1, err
    assert "run 0 (x0[2] = 100.0) cannot run" in err and "outside the state bounds" in err
    assert not out.exists()


def test_a_sweep_whose_runs_all_raise_exits_non_zero(capsys, tmp_path, monkeypatch):
    """Runs that raise inside the loop (after the controller was built) on an in-process
    cluster, so that the patched loop is the workers' too."""
    distributed = pytest.importorskip("distributed")
    from arm_sqp.sweep import runner

    def broken(*args, **kwargs):
        raise RuntimeError("the plant exploded")

    monkeypatch.setattr(runner, "run_closed_loop", broken)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0"
    ) as cluster:
        args = [
            "sweep", "--model", "closed-form", "--param", "seed=grid(1, 2)", *SETS,
            "--set", "scenario=noise", "--scheduler", cluster.scheduler_address,
            "--no-progress",
        ]  # fmt: skip
        code, out, err = run_main(capsys, *args, "--out", str(tmp_path / "all"))
        assert code == 1, err
        assert err.count("\n") == 1
        assert "all 2 runs raised (RuntimeError: the plant exploded)" in err
        assert "status    error 2" in out  # the summary and the files are still written
        assert (tmp_path / "all" / "summary.json").exists()
        monkeypatch.undo()
        code, _, err = run_main(capsys, *args, "--out", str(tmp_path / "fine"))
        assert code == 0, err


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_sweeps_on_other_robots_use_their_default_task(capsys, tmp_path, robot):
    pytest.importorskip("distributed")
    code, out, err = run_main(
        capsys, "sweep", "--robot", robot, "--set", "max_samples=5", "--param", "seed=grid(1,2)",
        "--workers", "1", "--out", str(tmp_path / "o"), "--no-progress", "--json",
    )  # fmt: skip
    assert code == 0, err
    table = pd.read_parquet(tmp_path / "o" / "runs.parquet")
    assert (table["status"] != "error").all(), table["error"].tolist()
    assert (table["samples_run"] == 5).all()
