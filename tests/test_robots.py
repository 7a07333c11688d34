"""Swap-in robots of example-robot-data: they load through Arm.from_urdf / load_robot and their
batched dynamics equal Pinocchio's own ``aba`` on a model built independently."""

from __future__ import annotations

import re
from os.path import join
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arm_sqp import Arm, ModelError
from arm_sqp.model.robots import (
    ROBOTS,
    RobotSpec,
    load_robot,
    package_dirs,
    robot_names,
    robot_urdf,
    robots_dir,
)

REQUIRED = ("double_pendulum", "ur5", "panda", "z1", "asr_twodof")


def random_states(model: pin.Model, n: int, seed: int):
    """States inside the position limits (or [-pi, pi] where unbounded), |v| <= 2, torques."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    lo, hi = np.where(lo < hi, lo, -np.pi), np.where(lo < hi, hi, np.pi)
    q = rng.uniform(lo, hi, (n, model.nq))
    v = rng.uniform(-2.0, 2.0, (n, model.nv))
    effort = np.where(model.effortLimit > 0, model.effortLimit, 10.0)
    tau = rng.uniform(-1.0, 1.0, (n, model.nv)) * effort
    return np.hstack([q, v]), tau


def independent_model(name: str) -> pin.Model:
    """Pinocchio's own URDF parser, then the spec's joints locked at the neutral position."""
    model = pin.buildModelFromUrdf(str(robot_urdf(name)))
    locked = ROBOTS[name].locked_joints
    if locked:
        q_ref = np.clip(pin.neutral(model), model.lowerPositionLimit, model.upperPositionLimit)
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in locked], q_ref)
    return model


def test_required_robots_are_listed():
    assert set(REQUIRED) <= set(ROBOTS)
    assert robot_names() == sorted(ROBOTS)
    assert all(isinstance(spec, RobotSpec) for spec in ROBOTS.values())
    assert ROBOTS["panda"].locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert ROBOTS["z1"].locked_joints == ("jointGripper",)
    assert ROBOTS["ur5"].end_effector == "tool0"


@pytest.mark.parametrize("name", ["double_pendulum", "ur5", "panda"])
def test_swap_in_dynamics_equal_pinocchio_aba(name):
    arm = load_robot(name)
    ref = independent_model(name)
    data = ref.createData()
    assert arm.nq == ref.nq and arm.joint_names == tuple(ref.names[1:])
    X, U = random_states(ref, 25, seed=20)
    f = arm.dynamics(X, U)
    assert f.shape == (25, 2 * arm.nq)
    for k in range(25):
        q, v = X[k, : arm.nq], X[k, arm.nq :]
        ddq = pin.aba(ref, data, q, v, U[k])
        np.testing.assert_array_equal(f[k, : arm.nq], v)
        np.testing.assert_allclose(f[k, arm.nq :], ddq, rtol=1e-9, atol=1e-9 * np.abs(ddq).max())
    # Arm.from_urdf directly gives the same arm as load_robot
    spec = ROBOTS[name]
    direct = Arm.from_urdf(
        robot_urdf(name), locked_joints=spec.locked_joints, end_effector=spec.end_effector
    )
    np.testing.assert_array_equal(direct.dynamics(X, U), f)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_swap_in_jacobians_vs_finite_differences(name):
    arm = load_robot(name)
    X, U = random_states(arm.model, 3, seed=21)
    _, A, B = arm.dynamics_jacobians(X, U)
    eps = 1e-6
    for k in range(3):
        cols = []
        for i in range(arm.nx):
            dx = np.zeros(arm.nx)
            dx[i] = eps
            cols.append((arm.dynamics(X[k] + dx, U[k]) - arm.dynamics(X[k] - dx, U[k])) / (2 * eps))
        A_fd = np.stack(cols, axis=1)
        np.testing.assert_allclose(A[k], A_fd, rtol=0, atol=1e-5 * max(1.0, np.abs(A_fd).max()))
        du = np.eye(arm.nu) * 1e-3
        B_fd = np.stack(
            [(arm.dynamics(X[k], U[k] + d) - arm.dynamics(X[k], U[k] - d)) / 2e-3 for d in du],
            axis=1,
        )
        np.testing.assert_allclose(B[k], B_fd, rtol=0, atol=1e-6 * max(1.0, np.abs(B_fd).max()))


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_every_robot_loads_with_its_end_effector(name):
    spec = ROBOTS[name]
    arm = load_robot(name)
    assert arm.name == name
    assert arm.ee_frame == spec.end_effector
    assert arm.model.existFrame(spec.end_effector)
    assert arm.model.frames[arm.ee_frame_id].name == spec.end_effector
    assert arm.model.nq == arm.model.nv == arm.nq  # fixed base, 1-DoF joints only
    assert not set(spec.locked_joints) & set(arm.joint_names)
    assert arm.package_dirs == package_dirs()
    X, U = random_states(arm.model, 4, seed=22)
    assert np.all(np.isfinite(arm.dynamics(X, U)))
    p = arm.end_effector(X[:, : arm.nq])
    assert p.shape == (4, 3) and np.all(np.isfinite(p))


def test_specs_match_example_robot_data_loaders():
    """Each spec names the loader's own URDF (and SRDF), and the loader is fixed-base."""
    erd = pytest.importorskip("example_robot_data")
    checked = 0
    for name, spec in ROBOTS.items():
        loader = erd.ROBOTS.get(name)
        if loader is None or name == "ur3":  # upstream maps "ur3" to the UR5 loader
            continue
        assert not loader.free_flyer, name
        assert spec.urdf == join(loader.path, loader.urdf_subpath, loader.urdf_filename), name
        if loader.srdf_filename:
            assert spec.srdf == join(loader.path, loader.srdf_subpath, loader.srdf_filename)
        checked += 1
    assert checked >= len(REQUIRED)
    for spec in ROBOTS.values():
        if spec.srdf is not None:
            assert (robots_dir() / spec.srdf).is_file(), spec.srdf


def test_package_dirs_resolve_mesh_uris():
    (base,) = package_dirs()
    for name in ("ur5", "panda", "z1"):
        uris = re.findall(r'filename="package://([^"]+)"', robot_urdf(name).read_text())
        assert uris, name
        for uri in uris:
            assert Path(base, uri).is_file(), uri
    arm = load_robot("ur5")
    visual = pin.buildGeomFromUrdf(
        arm.model, str(robot_urdf("ur5")), pin.GeometryType.VISUAL, package_dirs=package_dirs()
    )
    assert visual.ngeoms > 0
    assert all(Path(g.meshPath).is_file() for g in visual.geometryObjects)


def test_locking_and_overrides():
    panda = load_robot("panda")
    assert panda.nq == 7 and "panda_finger_joint1" not in panda.joint_names
    assert (
        load_robot("panda", locked_joints=[*ROBOTS["panda"].locked_joints, "panda_joint7"]).nq == 6
    )
    assert load_robot("ur5", end_effector="ee_link").ee_frame == "ee_link"
    assert load_robot("ur5", armature=[0.5] * 6).armature.tolist() == [0.5] * 6
    with pytest.raises(ModelError, match="'panda_finger_joint2' is a mimic joint"):
        load_robot("panda", locked_joints=())
    z1 = load_robot("z1")  # frame name shared by a fixed joint and a link
    assert z1.nq == 6 and z1.model.frames[z1.ee_frame_id].type == pin.FrameType.BODY


def test_double_pendulum_zero_limits_mean_unbounded():
    """Its URDF writes lower = upper = 0 (no limit set); that must not freeze the joints."""
    arm = load_robot("double_pendulum")
    assert np.all(arm.position_lower == -np.inf) and np.all(arm.position_upper == np.inf)
    assert np.all(arm.velocity_limit == np.inf) and np.all(arm.effort_limit == np.inf)
    panda = load_robot("panda")
    np.testing.assert_array_equal(panda.position_lower[:2], [-2.8973, -1.7628])


@pytest.mark.parametrize("bad", ["nope", "UR5", ""])
def test_unknown_robot(bad):
    with pytest.raises(ModelError, match=f"unknown robot {bad!r}; available robots: .*ur5"):
        load_robot(bad)
    with pytest.raises(ModelError, match="available robots"):
        robot_urdf(bad)
