"""Issue 24 item 4: the own plant against MuJoCo, in one run.

Prints

* forward dynamics: MuJoCo's ``qacc`` against Pinocchio's ABA (damping, friction zero) on
  random states of the report's arm, the UR5, the Panda and the 3-link arm;
* integration: the state difference one controller interval (h = 0.05 s) of each plant makes
  from the states of a nominal loop, against the own RK4 with 200 steps per interval (every
  plant with the URDF's ``<dynamics>``: the Panda's damping);
* closed loops: the report's four scenarios and a UR5 rest-to-rest move against the own plant
  and against MuJoCo (its default Euler at 2 ms): status, convergence time, errors, wall time;
* plant-only disturbances on the UR5 (2 kg on the tool, joint friction) against both plants,
  without an estimator: where the loop ends;
* with ``--plot DIR``: ``plants_<arm>.png``, the nominal loop against both plants and the
  MuJoCo loop's inputs replayed through the own plant.

    python benchmarks/bench_plants.py [--quick] [--plot out/]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from arm_sqp import Arm, load_robot
from arm_sqp.model.mujoco_model import mujoco_model
from arm_sqp.mpc import ClosedLoopConfig, PlantOptions, make_plant, run_closed_loop
from arm_sqp.mpc.plant_replay import replay

THREE_LINK = Path(__file__).resolve().parents[1] / "examples" / "three_link.urdf"
MUJOCO = PlantOptions(kind="mujoco")


def arms() -> dict:
    return {
        "two-link": Arm.from_urdf(),
        "ur5": load_robot("ur5"),
        "panda": load_robot("panda"),
        "three-link": Arm.from_urdf(THREE_LINK),
    }


def forward_dynamics(models: dict, samples: int) -> None:
    import mujoco

    print("forward dynamics, MuJoCo qacc against Pinocchio ABA (largest relative difference)")
    for name, arm in models.items():
        zeros = np.zeros(arm.nv)
        mj = mujoco_model(arm, viscous=zeros, coulomb=zeros)
        data = mujoco.MjData(mj.model)
        rng, worst = np.random.default_rng(0), 0.0
        lo, hi = (np.clip(b, -np.pi, np.pi) for b in (arm.position_lower, arm.position_upper))
        effort = np.minimum(arm.effort_limit, 20.0)
        for _ in range(samples):
            q, v = rng.uniform(lo, hi), rng.uniform(-2, 2, arm.nv)
            tau = rng.uniform(-effort, effort)
            data.qpos[mj.qpos], data.qvel[mj.dof], data.ctrl[:] = q, v, tau
            mujoco.mj_forward(mj.model, data)
            a = pin.aba(arm.model, arm.data, q, v, tau)
            worst = max(worst, np.abs(data.qacc[mj.dof] - a).max() / max(1, np.abs(a).max()))
        print(f"  {name:10s} {samples} states: {worst:.1e}")


def integration(models: dict) -> None:
    print("one interval (h = 0.05 s) from the states of the nominal loop: max |q| and |dq| "
          "difference from the own RK4 x 200")  # fmt: skip
    plants = [("own RK4 x 10 (default)", {})]  # all with the URDF's <dynamics> (the Panda's)
    for integrator in ("euler", "implicitfast", "rk4"):
        for step in (0.002, 0.0005):
            kind = PlantOptions(kind="mujoco", integrator=integrator, timestep=step)
            plants.append((f"MuJoCo {integrator} {1e3 * step:g} ms", {"plant": kind}))
    for name in ("two-link", "ur5", "panda"):
        arm = models[name]
        cfg = ClosedLoopConfig(plant=PlantOptions(urdf_dynamics=True)).resolved(arm)
        res = run_closed_loop(cfg, arm)

        def intervals(config, arm=arm, res=res):
            plant = make_plant(config, arm, res.X_path[0])
            out = []
            for k, u in enumerate(res.U):
                plant.x0 = res.X_path[k]
                plant.reset()
                out.append(plant.step(u))
            return np.array(out)

        ref = intervals(replace(cfg, plant_substeps=200))
        for label, change in plants:
            t0 = time.perf_counter()
            X = intervals(replace(cfg, **change))
            wall = time.perf_counter() - t0
            dq, dv = np.abs(X - ref)[:, : arm.nq].max(), np.abs(X - ref)[:, arm.nq :].max()
            print(f"  {name:9s} {label:24s} |q| {dq:8.1e}  |dq| {dv:8.1e}   "
                  f"{1e3 * wall / len(res.U):6.2f} ms per interval")  # fmt: skip


def loop_row(label: str, res, wall: float) -> None:
    t = "-" if res.convergence_time_s is None else f"{res.convergence_time_s:.1f}"
    tail = np.median(res.errors[-30:])
    print(f"  {label:34s} {res.status:12s} {t:>5s} s  final {res.final_error:.2e}  "
          f"median of the last 30 {tail:.2e}  {wall:5.1f} s")  # fmt: skip


def loops(models: dict, plot: Path | None) -> None:
    print("closed loops (report's Table III controller), own plant against MuJoCo")
    cases = [(s, models["two-link"], s) for s in ("nominal", "mismatch", "noise", "mismatch+noise")]
    cases.append(("UR5 nominal (default rest task)", models["ur5"], "nominal"))
    cases.append(("Panda nominal (default rest task)", models["panda"], "nominal"))
    for label, arm, scenario in cases:
        runs = {}
        for plant in (PlantOptions(), MUJOCO):
            t0 = time.perf_counter()
            runs[plant.kind] = run_closed_loop(
                ClosedLoopConfig(scenario=scenario, plant=plant), arm
            )
            loop_row(f"{label}, {plant.kind}", runs[plant.kind], time.perf_counter() - t0)
        if plot is not None and scenario == "nominal":
            from arm_sqp.viz.plot_base import save
            from arm_sqp.viz.plots_plant import plot_plants

            rep = replay(runs["mujoco"], arm, PlantOptions())
            name = {2: "two_link", 6: "ur5", 7: "panda"}[arm.nq]
            path = save(
                plot_plants(runs["own"], runs["mujoco"], rep, arm), plot / f"plants_{name}.png"
            )
            print(f"  wrote {path}; replay: one-interval difference max "
                  f"{rep.interval_difference.max():.1e}, open loop at the end "
                  f"{rep.open_loop_difference[-1]:.1e}")  # fmt: skip


def disturbances(ur5, samples: int) -> None:
    print(f"UR5, plant-only disturbances, no estimator ({samples} samples): where the loop ends")
    for label, options in (
        ("2 kg on tool0", dict(payload_mass=2.0)),
        ("Coulomb 2 Nm every joint", dict(coulomb_friction=2.0)),
        ("viscous 2 Nm s/rad every joint", dict(viscous_friction=2.0)),
    ):
        for kind in ("own", "mujoco"):
            cfg = ClosedLoopConfig(max_samples=samples, plant=PlantOptions(kind=kind, **options))
            t0 = time.perf_counter()
            res = run_closed_loop(cfg, ur5)
            loop_row(f"{label}, {kind}", res, time.perf_counter() - t0)
            dq = res.X[-1, : ur5.nq] - np.asarray(res.config.x_goal)[: ur5.nq]
            p = ur5.frame_position(res.X[-1, : ur5.nq])
            p_goal = ur5.frame_position(np.asarray(res.config.x_goal)[: ur5.nq])
            print(f"      q - q_goal = {np.array2string(dq, precision=3)} rad; tool0 "
                  f"{1e3 * np.linalg.norm(p - p_goal):.0f} mm off")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer states, no integration table")
    ap.add_argument("--plot", metavar="DIR", help="write plants_<arm>.png for the nominal loops")
    args = ap.parse_args()
    import mujoco

    print(f"MuJoCo {mujoco.__version__}, Pinocchio {pin.__version__}")
    models = arms()
    forward_dynamics(models, 20 if args.quick else 500)
    if not args.quick:
        integration(models)
    loops(models, Path(args.plot) if args.plot else None)
    disturbances(models["ur5"], 100 if args.quick else 150)


if __name__ == "__main__":
    main()
