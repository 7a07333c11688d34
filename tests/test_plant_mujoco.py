"""MuJoCo as an independent plant (arm_sqp/model/mujoco_model.py, arm_sqp/mpc/plant_mujoco.py):
its forward dynamics against Pinocchio's on the arms we use, the payload and the friction
against the own plant, effort limits, the closed loop against MuJoCo, and the command line
with and without MuJoCo."""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from arm_sqp import Arm
from arm_sqp.errors import ModelError
from arm_sqp.model.mujoco_model import check_dynamics, mujoco_model
from arm_sqp.model.robots import load_robot
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.plant import Plant
from arm_sqp.mpc.plant_disturbances import with_payload
from arm_sqp.mpc.plant_mujoco import MuJoCoPlant
from arm_sqp.mpc.plant_options import PlantOptions
from cli_helpers import last_json, run_main
from test_plant_disturbances import OFFSET, arm_named, random_states

mujoco = pytest.importorskip("mujoco")

ARMS = ["two_link", "ur5", "panda", "three_link", "ur5 elbow locked"]


def arm_case(name: str) -> Arm:
    if name == "ur5 elbow locked":  # a locked joint away from 0: its motion in the origin
        ur5 = load_robot("ur5")
        return Arm.from_urdf(
            ur5.urdf_path,
            locked_joints=["elbow_joint"],
            reference_configuration={"elbow_joint": 0.7},
            end_effector="tool0",
        )
    return arm_named(name)


def mj_accelerations(mj, q, v, tau) -> np.ndarray:
    data = mujoco.MjData(mj.model)
    data.qpos[mj.qpos], data.qvel[mj.dof], data.ctrl[:] = q, v, tau
    mujoco.mj_forward(mj.model, data)
    return data.qacc[mj.dof].copy()


def no_friction(arm):
    return dict(viscous=np.zeros(arm.nv), coulomb=np.zeros(arm.nv))


@pytest.mark.parametrize("name", ARMS)
def test_forward_dynamics_equals_pinocchio(name):
    """MuJoCo's qacc = Pinocchio's ABA with armature to 1e-8 (relative) on random states,
    damping and friction zero: a later difference is the plant's physics, not the loading."""
    arm = arm_case(name)
    mj = mujoco_model(arm, **no_friction(arm))
    for q, v, tau in random_states(arm, 30):
        a_pin = pin.aba(arm.model, arm.data, q, v, tau)
        scale = max(1.0, np.abs(a_pin).max())
        assert np.abs(mj_accelerations(mj, q, v, tau) - a_pin).max() <= 1e-8 * scale
    if arm.armature.any():  # MuJoCo alone would drop the URDF's <armature>
        mj.model.dof_armature[:] = 0.0
        assert np.abs(mj_accelerations(mj, q, v, tau) - a_pin).max() > 1e-3 * scale
        with pytest.raises(ModelError, match="other dynamics than Pinocchio"):
            check_dynamics(mj, arm)


def test_payload_against_the_own_plant():
    ur5 = load_robot("ur5")
    ours = with_payload(ur5, 2.0, OFFSET)
    mj = mujoco_model(
        ur5, **no_friction(ur5), payload_mass=2.0, payload_offset=OFFSET, reference=ours
    )
    for q, v, tau in random_states(ur5, 20, seed=1):
        a_pin = pin.aba(ours.model, ours.data, q, v, tau)
        assert np.abs(mj_accelerations(mj, q, v, tau) - a_pin).max() <= 1e-8 * max(
            1, np.abs(a_pin).max()
        )
    with pytest.raises(ModelError, match="other dynamics"):  # MuJoCo without the payload
        mujoco_model(ur5, **no_friction(ur5), reference=ours)
    # a second of the same inputs: MuJoCo's RK4 and the own plant's on the payload arm, both
    # with 2 ms steps (the same method on the same ODE)
    x0 = np.concatenate([q, v])
    options = PlantOptions(kind="mujoco", integrator="rk4", payload_mass=2.0, payload_offset=OFFSET)
    sim = MuJoCoPlant(ur5, x0, dt=0.05, options=options)
    own = Plant(ours, x0, dt=0.05, substeps=25)
    for k in range(20):
        u = ur5.gravity(q) * (1 + 0.1 * np.sin(k))
        np.testing.assert_allclose(sim.step(u), own.step(u), rtol=0, atol=1e-9)


def test_friction_torques_in_mujoco():
    arm = Arm.from_urdf()
    q0, v0 = np.array([0.3, 0.5]), np.array([1.0, -2.0])
    D, F = np.array([5.0, 3.0]), np.array([100.0, 60.0])
    mj = mujoco_model(arm, viscous=D, coulomb=F)
    data = mujoco.MjData(mj.model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = q0, v0, arm.gravity(q0)
    mujoco.mj_forward(mj.model, data)
    np.testing.assert_allclose(data.qfrc_passive, -D * v0, rtol=1e-12)
    np.testing.assert_allclose(data.qfrc_constraint, -F * np.sign(v0), rtol=1e-9)


@pytest.mark.parametrize(
    "load, v0",
    [((50.0, -50.0), (0, 0)), ((50.0, -50.0), (0.3, -0.4)), ((150.0, -50.0), (0, 0)),
     ((150.0, 150.0), (0, 0))],
    ids=["stick", "slide-then-stick", "one-breaks-away", "slide"],
)  # fmt: skip
def test_dry_friction_mujoco_against_the_own_plant(load, v0):
    """Stiction, sliding to a stop, breakaway of one joint and sliding: MuJoCo's RK4 against
    the own plant, 1 s on the report's arm with 100 Nm of friction on each joint."""
    arm = Arm.from_urdf()
    q0 = np.array([0.3, 0.5])
    x0 = np.concatenate([q0, v0])
    u = arm.gravity(q0) - np.array(load)
    options = PlantOptions(kind="mujoco", integrator="rk4", coulomb_friction=100.0)
    sim = MuJoCoPlant(arm, x0, dt=0.05, options=options)
    own = Plant(arm, x0, dt=0.05, coulomb=np.full(2, 100.0))
    X = np.array([own.step(u) for _ in range(20)])
    Y = np.array([sim.step(u) for _ in range(20)])
    assert np.abs(X - Y).max() < 1e-5  # MuJoCo's friction is a stiff soft constraint
    if load == (50.0, -50.0):  # held: the own plant exactly, MuJoCo creeping
        np.testing.assert_array_equal(X[-1, 2:], 0.0)
        assert np.abs(Y[-1, 2:]).max() < 3e-6


def test_effort_limits_clamp_the_motors():
    ur5 = load_robot("ur5")
    mj = mujoco_model(ur5, **no_friction(ur5))
    data = mujoco.MjData(mj.model)
    data.ctrl[:] = 1e4
    mujoco.mj_forward(mj.model, data)
    np.testing.assert_allclose(data.qfrc_actuator[mj.dof], ur5.effort_limit)


def test_steps_per_interval_and_repeated_runs():
    arm = Arm.from_urdf()
    x0 = np.array([-5.0, -4.0, 0.0, 0.0])
    sim = MuJoCoPlant(arm, x0, dt=0.05, options=PlantOptions(kind="mujoco", timestep=0.003))
    assert sim.steps == 17 and sim.timestep == pytest.approx(0.05 / 17)
    assert MuJoCoPlant(arm, x0, dt=0.05).steps == 25  # MuJoCo's 2 ms
    U = np.array([[800.0, 300.0], [700.0, 200.0]])
    first = sim.step(U)
    sim.reset()
    np.testing.assert_array_equal(sim.step(U), first)
    np.testing.assert_array_equal(sim.last_path[-1], first)


@pytest.mark.parametrize("name", ["two_link", "ur5"])
def test_nominal_loop_against_mujoco_converges_as_against_the_own_plant(name):
    arm = arm_named(name)
    own = run_closed_loop(ClosedLoopConfig(), arm)
    sim = run_closed_loop(ClosedLoopConfig(plant=PlantOptions(kind="mujoco")), arm)
    assert own.converged and sim.converged
    assert sim.convergence_time_s <= own.convergence_time_s + 0.3 + 1e-9
    n = min(len(sim.X), len(own.X))
    assert np.abs(sim.X[:n] - own.X[:n]).max() > 1e-6  # it is another plant


def test_payload_holds_the_ur5_off_target_in_both_plants():
    ur5 = load_robot("ur5")
    ends = {}
    for kind in ("own", "mujoco"):
        cfg = ClosedLoopConfig(max_samples=100, plant=PlantOptions(kind=kind, payload_mass=2.0))
        res = run_closed_loop(cfg, ur5)
        assert res.status == "max_samples" and res.final_error > 0.5
        ends[kind] = res.X[-1]
    np.testing.assert_allclose(ends["mujoco"], ends["own"], atol=2e-3)


def test_cli_closed_loop_against_mujoco(capsys):
    code, out, err = run_main(
        capsys, "closed-loop", "--plant", "mujoco", "--plant-timestep", "0.001", "--json"
    )
    assert code == 0, err
    res = last_json(out)
    assert res["plant"]["kind"] == "mujoco" and res["plant"]["timestep"] == 0.001
    assert res["converged"] and 7.9 <= res["convergence_time_s"] <= 8.6


def test_cli_without_mujoco_says_so_and_runs_nothing(capsys, monkeypatch):
    import arm_sqp.mpc.closed_loop as closed_loop

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError

    def must_not_run(*args, **kwargs):
        raise AssertionError("a controller was built without MuJoCo")

    monkeypatch.setattr(closed_loop, "build_controller", must_not_run)
    monkeypatch.setattr(closed_loop, "run_closed_loop", must_not_run)
    code, out, err = run_main(capsys, "closed-loop", "--plant", "mujoco")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "pip install 'arm-sqp[sim]'" in err


def test_replay_and_the_figure_of_both_plants(tmp_path):
    from arm_sqp.mpc.plant_replay import replay
    from arm_sqp.viz.plot_base import save
    from arm_sqp.viz.plots_plant import plot_plants

    arm = Arm.from_urdf()
    cfg = ClosedLoopConfig(max_samples=40)
    own = run_closed_loop(cfg, arm)
    sim = run_closed_loop(replace(cfg, plant=PlantOptions(kind="mujoco")), arm)
    same = replay(own, arm, PlantOptions())  # the own loop through the own plant: no difference
    assert same.open_loop_difference.max() == 0.0 and same.interval_difference.max() == 0.0
    other = replay(sim, arm, PlantOptions())
    assert 1e-6 < other.interval_difference.max() < 2e-3  # MuJoCo's Euler, 2 ms steps
    np.testing.assert_array_equal(other.X_recorded, sim.X_path)
    fig = plot_plants(own, sim, other, arm)
    assert sum(len(ax.lines) for ax in fig.axes) >= 12
    assert save(fig, tmp_path / "plants.png").stat().st_size > 10_000


def test_sweep_without_mujoco_says_so_and_runs_nothing(capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    code, out, err = run_main(
        capsys, "sweep", "--set", "plant.kind=mujoco", "--out", str(tmp_path / "sweep")
    )
    assert code == 2 and err.count("\n") == 1 and "pip install 'arm-sqp[sim]'" in err
    assert not (tmp_path / "sweep").exists()
