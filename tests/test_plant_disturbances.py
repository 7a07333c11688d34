"""The own plant's disturbances (arm_sqp/mpc/plant_disturbances.py) against independent
computations: a payload against Pinocchio loading the same payload from a URDF, the dry-friction
step against a QP solver, sliding friction against scipy's DOP853 of the ODE, stiction; the
options (PlantOptions) as config fields and sweep inputs."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from arm_sqp import Arm
from arm_sqp.errors import InputError
from arm_sqp.model.lagrangian import LagrangianArm
from arm_sqp.model.robots import load_robot
from arm_sqp.mpc.closed_loop import ClosedLoopConfig
from arm_sqp.mpc.plant import Plant
from arm_sqp.mpc.plant_disturbances import _coulomb_bvls, coulomb_velocity, with_payload
from arm_sqp.mpc.plant_options import PlantOptions, make_plant
from arm_sqp.sweep import SweepSpec
from arm_sqp.sweep.runner import ArmSpec, RunTask, WorkerCache, execute
from arm_sqp.sweep.spec import PlannedRun, apply_values, base_config, check_names

THREE_LINK = "examples/three_link.urdf"
OFFSET = (0.02, -0.01, 0.05)


def arm_named(name: str) -> Arm:
    if name == "two_link":
        return Arm.from_urdf()
    if name == "three_link":
        from pathlib import Path

        return Arm.from_urdf(Path(__file__).resolve().parents[1] / THREE_LINK)
    return load_robot(name)


def urdf_with_payload(arm: Arm, mass: float, offset, path) -> Arm:
    """``arm`` loaded again from its URDF with a link of ``mass`` at ``offset`` in the
    end-effector link, fixed to it: Pinocchio's parser lumps it in, not our code."""
    root = ET.parse(arm.urdf_path).getroot()
    link = ET.SubElement(root, "link", name="payload_link")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(map(str, offset)), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=str(mass))
    ET.SubElement(
        inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0"
    )  # a point mass
    joint = ET.SubElement(root, "joint", name="payload_joint", type="fixed")
    ET.SubElement(joint, "parent", link=arm.ee_frame)
    ET.SubElement(joint, "child", link="payload_link")
    ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
    path.write_text(ET.tostring(root, encoding="unicode"))
    return Arm.from_urdf(
        path,
        locked_joints=arm.locked_joints,
        end_effector=arm.ee_frame,
        armature=arm.armature,
    )


def random_states(arm: Arm, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    lo = np.clip(arm.position_lower, -np.pi, np.pi)
    hi = np.clip(arm.position_upper, -np.pi, np.pi)
    effort = np.minimum(arm.effort_limit, 20.0)  # MuJoCo's motors clamp at the limits
    for _ in range(n):
        yield rng.uniform(lo, hi), rng.uniform(-2, 2, arm.nv), rng.uniform(-effort, effort)


@pytest.mark.parametrize("name", ["two_link", "ur5", "panda", "three_link"])
def test_payload_plant_equals_pinocchio_with_the_payload_in_the_urdf(name, tmp_path):
    arm = arm_named(name)
    ours = with_payload(arm, 2.0, OFFSET)
    theirs = urdf_with_payload(arm, 2.0, OFFSET, tmp_path / "payload.urdf")
    for q, v, tau in random_states(arm, 20):
        a_ours = pin.aba(ours.model, ours.data, q, v, tau)
        a_theirs = pin.aba(theirs.model, theirs.data, q, v, tau)
        a_none = pin.aba(arm.model, arm.data, q, v, tau)
        scale = max(1.0, np.abs(a_theirs).max())
        assert np.abs(a_ours - a_theirs).max() <= 1e-10 * scale
        assert np.abs(a_none - a_theirs).max() > 1e-4 * scale  # the payload matters
    # the own plant carries it: one interval of the plant against RK4 of the URDF model
    x0 = np.concatenate([q, v])
    plant_options = PlantOptions(payload_mass=2.0, payload_offset=OFFSET, urdf_dynamics=True)
    plant = make_plant(ClosedLoopConfig(plant=plant_options), arm, x0)
    cfg = ClosedLoopConfig()
    # (with the URDF's <dynamics damping>, as urdf_dynamics asks: the Panda's 0.003)
    damping = np.asarray(theirs.model.damping)
    reference = Plant(theirs, x0, dt=cfg.h, substeps=cfg.plant_substeps, viscous=damping)
    u = arm.gravity(q)
    np.testing.assert_allclose(plant.step(u), reference.step(u), rtol=0, atol=1e-9)
    assert arm.model.inertias[-1] == arm_named(name).model.inertias[-1]  # arm untouched


def test_a_payload_needs_a_urdf_arm():
    cfg = ClosedLoopConfig(plant=PlantOptions(payload_mass=1.0))
    with pytest.raises(InputError, match="payload needs a URDF arm"):
        make_plant(cfg, LagrangianArm.exact(), np.array([-5.0, -4, 0, 0]))


def _qp_reference(M, v, impulse):
    """min 1/2 (w - v)' M (w - v) + impulse' t  s.t.  -t <= w <= t, by Clarabel."""
    from qpsolvers import solve_qp
    from scipy import sparse

    n = v.size
    P = np.zeros((2 * n, 2 * n))
    P[:n, :n] = M
    q = np.concatenate([-M @ v, impulse])
    eye = np.eye(n)
    G = np.block([[eye, -eye], [-eye, -eye]])
    tol = dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    P, G = sparse.csc_matrix(P), sparse.csc_matrix(G)
    sol = solve_qp(P, q, G, np.zeros(2 * n), solver="clarabel", **tol)
    return sol[:n]


def test_dry_friction_step_against_a_qp_solver():
    rng = np.random.default_rng(3)
    paths = {"stick": 0, "slide": 0, "mixed": 0}
    for trial in range(60):
        n = int(rng.integers(2, 8))
        A = rng.standard_normal((n, n))
        M = A @ A.T + 0.1 * np.eye(n)
        v = rng.standard_normal(n)
        impulse = np.abs(rng.standard_normal(n)) * rng.choice([0.1, 1.0, 3.0])
        impulse[rng.random(n) < 0.2] = 0.0  # joints without friction
        w, z = coulomb_velocity(M, v, impulse)
        ref = _qp_reference(M, v, impulse)
        np.testing.assert_allclose(w, ref, atol=1e-7, err_msg=f"trial {trial}")
        np.testing.assert_allclose(z, M @ (v - w), atol=1e-10)
        # optimality: sliding joints at their bound, stuck ones within it, exactly at rest
        rough, moving = impulse > 0, w != 0
        np.testing.assert_allclose(z[rough & moving], (impulse * np.sign(w))[rough & moving])
        assert np.all(np.abs(z[rough & ~moving]) <= impulse[rough & ~moving] * (1 + 1e-9))
        assert np.all(np.abs(z[~rough]) <= 1e-10)
        np.testing.assert_allclose(_coulomb_bvls(M, v, M @ v, impulse)[0], w, atol=1e-9)
        key = "stick" if not moving[rough].any() else "slide" if moving[rough].all() else "mixed"
        paths[key] += 1
    assert min(paths.values()) >= 3, paths  # every regime was met


def _ode_path(arm, x0, u, viscous, coulomb_torque, T):
    nq = arm.nq

    def rhs(_t, x):
        tau = u - viscous * x[nq:] - coulomb_torque
        return arm._f(x[None], tau[None])[0]

    return solve_ivp(rhs, (0, T), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)


def test_sliding_friction_against_the_ode():
    """While no joint turns round, dry friction is the constant torque -F sign(dq): the plant
    against DOP853 of that ODE (the plant's friction step is RK4-accurate there)."""
    arm = load_robot("ur5")
    q0 = np.array([0.3, -1.0, 1.2, -0.5, 0.8, 0.2])
    v0 = np.array([1.5, -1.2, 1.4, 2.0, -1.6, 1.8])
    x0 = np.concatenate([q0, v0])
    u = pin.rnea(arm.model, arm.data, q0, v0, np.zeros(arm.nv))
    D, F = np.full(arm.nv, 0.02), np.linspace(0.02, 0.08, arm.nv)
    sol = _ode_path(arm, x0, u, D, F * np.sign(v0), 0.05)
    assert np.all(np.sign(sol.y[arm.nq :]) == np.sign(v0)[:, None])  # it slides throughout
    plant = Plant(arm, x0, dt=0.05, substeps=10, viscous=D, coulomb=F)
    np.testing.assert_allclose(plant.step(u), sol.y[:, -1], rtol=0, atol=1e-8)
    # viscous friction alone, also on the adaptive plant
    sol = _ode_path(arm, x0, u, D * 5, 0.0, 0.05)
    for method in ("rk4", "adaptive"):
        plant = Plant(arm, x0, dt=0.05, method=method, viscous=D * 5)
        np.testing.assert_allclose(plant.step(u), sol.y[:, -1], rtol=0, atol=1e-8)


def test_stiction_holds_a_loaded_arm_and_breaks_away_above_the_friction():
    arm = Arm.from_urdf()
    q0 = np.array([0.3, 0.5])
    x0 = np.concatenate([q0, np.zeros(2)])
    gravity = arm.gravity(q0)  # 1e2..1e3 Nm
    plant = Plant(arm, x0, dt=0.05, coulomb=np.full(2, 100.0))
    for _ in range(20):  # 1 s, 50 Nm either way below the friction
        x = plant.step(gravity - np.array([50.0, -50.0]))
    np.testing.assert_array_equal(x, x0)
    plant.reset()
    for _ in range(20):  # joint 1 is pushed 150 Nm: it slides, joint 2 stays stuck
        x = plant.step(gravity - np.array([150.0, -50.0]))
    assert x[0] < q0[0] - 0.1 and x[2] < -0.1
    assert x[1] == q0[1] and x[3] == 0.0
    # without friction the same torques move both joints
    free = Plant(arm, x0, dt=0.05)
    for _ in range(20):
        x = free.step(gravity - np.array([50.0, -50.0]))
    assert np.all(np.abs(x[:2] - q0) > 0.05)


def test_plant_options_are_checked():
    for bad, match in (
        (dict(kind="bullet"), "unknown plant kind"),
        (dict(payload_mass=-1.0), "payload mass must be >= 0"),
        (dict(payload_offset=(0.0, 1.0)), "payload offset must be 3 finite numbers"),
        (dict(coulomb_friction=-0.1), "Coulomb friction must be finite and >= 0"),
        (dict(viscous_friction=[[1.0]]), "one number or one per joint"),
        (dict(timestep=0.001), "plant timestep is MuJoCo's step"),
        (dict(kind="mujoco", timestep=0.0), "timestep must be positive"),
        (dict(integrator="rk4"), "is MuJoCo's"),
        (dict(urdf_dynamics="yes"), "urdf_dynamics must be true, false or none"),
    ):
        with pytest.raises(InputError, match=match):
            PlantOptions(**bad)
    with pytest.raises(InputError, match="plant must be PlantOptions"):
        ClosedLoopConfig(plant={"kind": "own"})
    with pytest.raises(InputError, match="has 2 values but ur5 has 6 joints"):
        PlantOptions(coulomb_friction=(1.0, 2.0)).friction(load_robot("ur5"))
    with pytest.raises(InputError, match="adaptive ODE solver"):
        Plant(Arm.from_urdf(), np.zeros(4), method="adaptive", coulomb=np.ones(2))


def test_the_urdf_dynamics_element_where_the_plant_has_it():
    panda = load_robot("panda")  # <dynamics damping="0.003" friction="0.0"/> on each arm joint
    for options, damping in (
        (PlantOptions(viscous_friction=0.01), 0.01),  # own: Pinocchio ignores <dynamics>
        (PlantOptions(viscous_friction=0.01, urdf_dynamics=True), 0.013),
        (PlantOptions(kind="mujoco", viscous_friction=0.01), 0.013),  # MuJoCo reads it
        (PlantOptions(kind="mujoco", urdf_dynamics=False), 0.0),
    ):
        viscous, coulomb = options.friction(panda)
        np.testing.assert_allclose(viscous, damping, err_msg=str(options))
        np.testing.assert_allclose(coulomb, 0.0)


def test_plant_options_are_sweep_inputs():
    base = base_config(SweepSpec(base={"plant.coulomb_friction": 2.0, "N": 10}))
    assert base.plant == PlantOptions(coulomb_friction=2.0)
    swept = apply_values(base, {"plant.payload_mass": 1.5, "plant.kind": "mujoco"})
    assert swept.plant == PlantOptions(kind="mujoco", payload_mass=1.5, coulomb_friction=2.0)
    check_names(SweepSpec(params={"plant.payload_mass": "grid(0, 1)"}), base, ())
    with pytest.raises(InputError, match="plant fields are"):
        apply_values(base, {"plant.mass": 1.0})


def test_a_sweep_run_carries_its_payload_and_reuses_the_controller():
    base = ClosedLoopConfig(max_samples=100)
    cache, rows = WorkerCache(), []
    for run, mass in enumerate((0.0, 30.0, 0.0)):
        task = RunTask(base, ArmSpec(), PlannedRun(run, {"plant.payload_mass": mass}))
        rows.append(execute(task, cache))
    assert cache.built == 1 and cache.reused == 2  # the plant is not the controller's
    assert rows[0]["final_error_true"] == rows[2]["final_error_true"]
    assert rows[1]["final_error_true"] > 10 * rows[0]["final_error_true"]
