"""Sweep specs: parsing, the plan, bad specs refused before anything runs, the CLI, summary
statistics and the results table on disk."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from arm_sqp.errors import DependencyError, InputError
from arm_sqp.sweep import SweepSpec, parse_distribution, prepare_sweep, wilson_interval
from arm_sqp.sweep.distributions import Distribution
from arm_sqp.sweep.spec import read_spec_file, spec_from_dict
from cli_helpers import last_json, run_main
from sweep_helpers import QUICK_BASE, quick_spec


def test_distributions_parse_from_text_and_tables():
    assert parse_distribution("uniform(0.8, 1.2)") == Distribution("uniform", (0.8, 1.2))
    assert parse_distribution({"uniform": [0.8, 1.2]}) == Distribution("uniform", (0.8, 1.2))
    assert parse_distribution("linspace(0, 1, 3)").args == (0.0, 0.5, 1.0)
    assert parse_distribution("grid(pi/2, 1)").args == (math.pi / 2, 1)
    assert parse_distribution("choice('a', b)").args == ("a", "b")
    assert parse_distribution("0.5") == 0.5


def test_plan_is_fixed_by_the_seed_and_draws_within_support():
    spec = SweepSpec(
        params={"x0[0]": "uniform(-5.5, -4.5)", "seed": "integers(0, 9)", "N": "grid(10, 12)"},
        base=dict(QUICK_BASE, scenario="noise"),
        runs=50,
        model="closed-form",
    )
    a, b = prepare_sweep(spec).plan, prepare_sweep(spec).plan
    assert a == b and len(a) == 100
    x = np.array([r.values["x0[0]"] for r in a])
    assert x.min() >= -5.5 and x.max() <= -4.5 and np.unique(x).size == 100
    assert {r.values["seed"] for r in a} <= set(range(10))
    assert [r.values["N"] for r in a] == [10] * 50 + [12] * 50  # grid x runs
    other = prepare_sweep(SweepSpec(**{**spec.__dict__, "seed": 1})).plan
    assert [r.values["x0[0]"] for r in other] != list(x)
    # adding an input leaves the others' draws alone
    more = dict(spec.params, **{"x0[1]": "uniform(-4.5, -3.5)"})
    plan3 = prepare_sweep(SweepSpec(**{**spec.__dict__, "params": more})).plan
    assert [r.values["x0[0]"] for r in plan3] == list(x)


def test_spec_files_toml_yaml_json_agree(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text(
        'runs = 3\nmodel = "closed-form"\n[base]\nscenario = "noise"\nN = 10\n'
        '[params]\nseed = "integers(0, 5)"\nnoise_std = {uniform = [0.0, 0.01]}\n'
    )
    yaml = tmp_path / "s.yaml"
    yaml.write_text(
        "runs: 3\nmodel: closed-form\nbase: {scenario: noise, N: 10}\n"
        "params: {seed: 'integers(0, 5)', noise_std: {uniform: [0.0, 0.01]}}\n"
    )
    plans = [prepare_sweep(spec_from_dict(read_spec_file(p))).plan for p in (toml, yaml)]
    spec = spec_from_dict(read_spec_file(toml))
    js = tmp_path / "s.json"
    js.write_text(json.dumps(spec.to_dict()))
    plans.append(prepare_sweep(spec_from_dict(read_spec_file(js))).plan)
    assert plans[0] == plans[1] == plans[2]


@pytest.mark.parametrize(
    ("params", "base", "message"),
    [
        ({"mass_scale": "uniform(0.8, 1.2)"}, {}, "unknown parameter 'mass_scale'"),
        ({"mismatch.b9": "uniform(1, 2)"}, {}, "unknown parameter 'mismatch.b9'"),
        ({"mismatch.scale": "uniform(1.2, 0.8)"}, {}, "empty range"),
        ({"seed": "grid()"}, {}, "empty range"),
        ({"seed": "integers(5, 2)"}, {}, "lo <= hi"),
        ({"noise_std": "normal(0.001, -1)"}, {}, "std >= 0"),
        ({"noise_std": "uniform(-0.1, 0.1)"}, {}, "can be negative"),
        ({"seed": "integers(0, 3)"}, {"scenario": "windy"}, "unknown scenario 'windy'"),
        ({"seed": "integers(0, 3)"}, {"noise_std": -1.0}, "noise_std must be a non-negative"),
        ({"mismatch.scale": "uniform(-1, 2)"}, {}, "scale factors must be > 0"),
        ({"x0[7]": "uniform(0, 1)"}, {}, "x0 has 4 components"),
        ({"rti.warp": "grid(1)"}, {}, "unknown parameters ['rti.warp']"),
        ({"noise_std": "uniform(0, 1)"}, {"scenario": "mismatch"}, "measures the exact state"),
        ({"mismatch.scale": "uniform(0.8, 1)"}, {"scenario": "noise"}, "has no model error"),
        ({"max_samples": "grid(10, 0)"}, {}, "run 2 (max_samples = 0)"),
    ],
)
def test_bad_specs_are_refused_before_anything_runs(params, base, message):
    with pytest.raises(InputError) as info:
        prepare_sweep(
            SweepSpec(params=params, base=dict(QUICK_BASE, **base), runs=2, model="closed-form")
        )
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_cli_bad_spec_one_line_exit_2_nothing_written(capsys, tmp_path):
    out = tmp_path / "never"
    code, stdout, err = run_main(
        capsys, "sweep", "--model", "closed-form", "--param", "mismatch.bogus=uniform(1,2)",
        "--set", "scenario=mismatch", "--out", str(out),
    )  # fmt: skip
    assert code == 2
    assert err.count("\n") == 1 and "unknown parameter 'mismatch.bogus'" in err
    assert "Traceback" not in err and not out.exists()
    code, _, err = run_main(capsys, "sweep", str(tmp_path / "missing.toml"))
    assert code == 2 and "does not exist" in err


def test_missing_extra_is_one_line_with_the_install_command(capsys, monkeypatch):
    import importlib

    real = importlib.import_module

    def fake(name, *a, **k):
        if name == "distributed":
            raise ImportError("No module named 'distributed'")
        return real(name, *a, **k)

    monkeypatch.setattr(importlib, "import_module", fake)
    from arm_sqp.sweep import require_sweep_extra

    with pytest.raises(DependencyError, match=r"pip install 'arm-sqp\[sweep\]'"):
        require_sweep_extra()
    code, _, err = run_main(capsys, "sweep", "--model", "closed-form")
    assert code == 2 and err.count("\n") == 1 and "arm-sqp[sweep]" in err


def test_wilson_interval_solves_its_defining_equation():
    z = 1.959963984540054
    for k, n in ((0, 10), (3, 10), (10, 10), (187, 200), (1, 1000)):
        lo, hi = wilson_interval(k, n)
        p = k / n
        for bound in (lo, hi):
            if 0 < bound < 1:  # |p_hat - p| = z sqrt(p (1 - p) / n)
                assert abs(abs(p - bound) - z * math.sqrt(bound * (1 - bound) / n)) < 1e-12
        assert lo <= p <= hi
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_cli_sweep_writes_table_summary_figures_and_reruns_a_worst_case(capsys, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "cli"
    args = [
        "sweep", "--model", "closed-form", "--runs", "3",
        "--param", "mismatch.scale=uniform(0.8, 1.2)", "--param", "seed=integers(0, 99)",
        "--param", "x0[0]=uniform(-5.2, -4.8)", "--param", "x0[1]=uniform(-4.2, -3.8)",
        *[a for k, v in QUICK_BASE.items() for a in ("--set", f"{k}={v}")],
        "--workers", "1", "--out", str(out), "--no-progress", "--json",
    ]  # fmt: skip
    code, stdout, err = run_main(capsys, *args)
    assert code == 0, err
    summary = last_json(stdout)
    assert summary["runs"] == 3 and len(summary["worst"]) == 3
    names = {p.rsplit("/", 1)[-1] for p in summary["files"]}
    assert {"runs.parquet", "runs.csv", "convergence_times.png"} <= names
    assert {"mismatch_vs_time.png", "success_over_start_box.png"} <= names
    assert json.loads((out / "summary.json").read_text())["runs"] == 3
    import pandas as pd

    table = pd.read_parquet(out / "runs.parquet")
    worst = summary["worst"][0]
    cmd = worst["command"].split()
    assert cmd[:3] == ["arm-sqp", "sweep", str(out / "sweep.json")]
    code, stdout, _ = run_main(capsys, *cmd[1:], "--json")
    again = last_json(stdout)
    row = table.set_index("run").loc[worst["run"]]
    assert again["final_error_true"] == row["final_error_true"]  # the rerun is the same loop
    assert again["mismatch.scale"] == row["mismatch.scale"]
    assert code == (0 if row["converged"] else 1)
    assert (out / f"run-{worst['run']}" / "closed_loop.png").stat().st_size > 10_000
    # the same --out without --resume is refused, a different spec cannot resume it
    code, _, err = run_main(capsys, *args)
    assert code == 2 and "--resume" in err
    code, _, err = run_main(capsys, *args, "--resume", "--seed", "4")
    assert code == 2 and "different sweep" in err


def test_truncated_csv_line_is_dropped_on_resume(tmp_path):
    from arm_sqp.sweep.table import ResultTable

    types = {"run": "int", "x": "float", "status": "str"}
    meta = {"fingerprint": "abc"}
    t = ResultTable(tmp_path, types, meta, resume=False)
    t.add({"run": 0, "x": 0.1, "status": "converged"})
    t.add({"run": 1, "x": float("nan"), "status": "error"})
    t.close()
    with (tmp_path / "runs.csv").open("a") as f:
        f.write("2,0.3")  # a kill in the middle of a line
    t2 = ResultTable(tmp_path, types, meta, resume=True)
    assert t2.done == {0, 1}
    assert t2.rows[0]["x"] == 0.1 and math.isnan(t2.rows[1]["x"])
    t2.add({"run": 2, "x": 0.3, "status": "converged"})
    t2.add({"run": 2, "x": 0.3, "status": "converged"})  # a duplicate is ignored
    df = t2.close()
    assert list(df["run"]) == [0, 1, 2]
    assert (tmp_path / "runs.csv").read_text().splitlines()[-1] == "2,0.3,converged"


def test_quick_spec_is_valid():
    assert len(prepare_sweep(quick_spec()).plan) == 8


def test_run_metrics_read_a_closed_loop_result():
    from dataclasses import replace

    from arm_sqp import LagrangianArm
    from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
    from arm_sqp.sweep.runner import run_metrics

    plant = LagrangianArm.exact()
    res = run_closed_loop(ClosedLoopConfig(N=10, max_samples=6, h=0.2, sample_time=0.2), plant)
    m = run_metrics(res, plant)
    assert m["status"] == "max_samples" and m["samples_run"] == 6
    assert m["final_error_true"] == pytest.approx(np.linalg.norm(res.X[-1] - res.x_goal))
    assert m["final_error_measured"] == pytest.approx(np.linalg.norm(res.Y[-1] - res.x_goal))
    # the start is far from the goal: the first inputs sit on their bounds
    at = np.any(np.isclose(np.abs(res.U), 1000.0), axis=1)
    assert m["saturation_fraction"] == pytest.approx(at.mean()) and at.any()
    vmax = plant.velocity_limit
    over = max(0.0, float(np.max(np.abs(res.X_path[:, 2:]) - vmax)))
    assert m["max_violation"] == pytest.approx(over)
    X = res.X_path.copy()
    X[-1] = np.nan
    assert run_metrics(replace(res, X_path=X), plant)["status"] == "diverged"


@pytest.mark.parametrize(("stop_on", "converge"), [("true", "stay"), ("measured", "first")])
def test_convergence_columns_agree_with_the_loop_on_its_own_error(stop_on, converge):
    """The post-hoc rule gives the loop's own convergence sample on the error it watched."""
    from arm_sqp import LagrangianArm
    from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
    from arm_sqp.sweep.runner import run_metrics

    plant = LagrangianArm.exact()
    cfg = ClosedLoopConfig(
        scenario="noise", N=20, h=0.1, sample_time=0.1, max_samples=120, tol=2e-2,
        noise_std=1e-3, stop_on=stop_on, converge=converge, stay_time=0.5,
    )  # fmt: skip
    res = run_closed_loop(cfg, plant)
    assert res.converged
    m = run_metrics(res, plant)
    assert m[f"converged_{stop_on}"] and m["converged"]
    assert m[f"convergence_time_{stop_on}_s"] == pytest.approx(res.convergence_time_s)
    assert m["convergence_time_s"] == pytest.approx(res.convergence_time_s)


def test_base_fields_by_name_and_sub_field():
    from arm_sqp.sweep.spec import base_config

    spec = SweepSpec(base={"rti.sqp_iterations": 2, "x0": [-5, -4, 0, 0], "Q": 3.0})
    config = base_config(spec)
    assert config.rti.sqp_iterations == 2 and config.x0 == (-5.0, -4.0, 0.0, 0.0)
    assert config.Q == 3.0
    with pytest.raises(InputError, match="unknown base parameters"):
        base_config(SweepSpec(base={"Qx": 1.0}))


def test_loop_fields_are_config_fields():
    """A renamed config field must not silently leave the controller key."""
    from arm_sqp.sweep.runner import LOOP_FIELDS
    from arm_sqp.sweep.spec import config_fields

    assert set(LOOP_FIELDS) <= set(config_fields())
