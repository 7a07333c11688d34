"""Fixed-base arms of example-robot-data, loaded through :meth:`arm_sqp.Arm.from_urdf`.

The PyPI package ``example-robot-data`` installs the robot files under its cmeel prefix,
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/``; its meshes are referenced
as ``package://example-robot-data/robots/...``, so the folder to give Pinocchio (and the
viewer) is ``share/``, two levels above ``robots/`` -- as the loaders of
``example_robot_data.robots_loader`` do (``package_dirs=[join(model_path, "../..")]``).

Each entry of :data:`ROBOTS` mirrors one loader class of ``example_robot_data`` (its ``path``,
``urdf_subpath``, ``urdf_filename`` and ``srdf_filename``), restricted to fixed-base arms that
load with 1-DoF joints.  ``example_robot_data.load()`` is not used: it builds its own model
(with a free-flyer for some robots) and ignores arm_sqp's joint handling.  Upstream maps the
name ``ur3`` to the UR5 loader; here ``ur3`` is the UR3 file.

Example
-------
>>> from arm_sqp.model.robots import load_robot
>>> arm = load_robot("panda")          # the two finger joints are locked
>>> arm.nq, arm.ee_frame
(7, 'panda_hand_tcp')
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from pathlib import Path

from ..errors import ModelError
from .arm import Arm

_ROBOTS_SUBDIR = Path("share", "example-robot-data", "robots")


@dataclass(frozen=True)
class RobotSpec:
    """Where one example-robot-data arm lives and how arm_sqp loads it.

    Attributes
    ----------
    urdf : str
        URDF path relative to the ``robots`` folder of example-robot-data.
    end_effector : str
        Name of the frame whose position is the end effector.
    locked_joints : tuple of str
        Joints removed by default (grippers, mimic finger joints), held at the neutral
        configuration clipped into their limits.
    srdf : str or None
        SRDF path relative to the ``robots`` folder (reference postures), if upstream has one.
    description : str
        One line for listings.
    """

    urdf: str
    end_effector: str
    locked_joints: tuple[str, ...] = ()
    srdf: str | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.urdf.endswith(".urdf") or Path(self.urdf).is_absolute():
            raise ModelError(f"RobotSpec.urdf must be a relative .urdf path, got {self.urdf!r}")
        object.__setattr__(self, "locked_joints", tuple(self.locked_joints))


ROBOTS: dict[str, RobotSpec] = {
    "double_pendulum": RobotSpec(
        urdf="double_pendulum_description/urdf/double_pendulum.urdf",
        end_effector="link2",
        description="2-DoF double pendulum (revolute joints, no position limits)",
    ),
    "double_pendulum_continuous": RobotSpec(
        urdf="double_pendulum_description/urdf/double_pendulum_continuous.urdf",
        end_effector="link2",
        description="2-DoF double pendulum with continuous joints",
    ),
    "double_pendulum_simple": RobotSpec(
        urdf="double_pendulum_description/urdf/double_pendulum_simple.urdf",
        end_effector="link3",
        description="2-DoF double pendulum, simple geometry",
    ),
    "asr_twodof": RobotSpec(
        urdf="asr_twodof_description/urdf/TwoDofs.urdf",
        end_effector="Tip",
        description="2-DoF planar arm (qbrobotics, ASR)",
    ),
    "ur3": RobotSpec(
        urdf="ur_description/urdf/ur3_robot.urdf",
        end_effector="tool0",
        description="Universal Robots UR3, 6 DoF",
    ),
    "ur5": RobotSpec(
        urdf="ur_description/urdf/ur5_robot.urdf",
        end_effector="tool0",
        srdf="ur_description/srdf/ur5.srdf",
        description="Universal Robots UR5, 6 DoF",
    ),
    "ur10": RobotSpec(
        urdf="ur_description/urdf/ur10_robot.urdf",
        end_effector="tool0",
        description="Universal Robots UR10, 6 DoF",
    ),
    "panda": RobotSpec(
        urdf="panda_description/urdf/panda.urdf",
        end_effector="panda_hand_tcp",
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
        srdf="panda_description/srdf/panda.srdf",
        description="Franka Emika Panda, 7 DoF (finger joints locked)",
    ),
    "z1": RobotSpec(
        urdf="z1_description/urdf/z1.urdf",
        end_effector="gripperStator",
        locked_joints=("jointGripper",),
        srdf="z1_description/srdf/z1.srdf",
        description="Unitree Z1, 6 DoF (gripper joint locked)",
    ),
    "xarm7": RobotSpec(
        urdf="xarm_description/urdf/xarm7.urdf",
        end_effector="link_eef",
        srdf="xarm_description/srdf/xarm7.srdf",
        description="UFactory xArm7, 7 DoF",
    ),
    "kinova": RobotSpec(
        urdf="kinova_description/robots/kinova.urdf",
        end_effector="j2s6s200_end_effector",
        srdf="kinova_description/srdf/kinova.srdf",
        description="Kinova Jaco j2s6s200, 6 DoF (three continuous joints)",
    ),
    "bravo7_no_ee": RobotSpec(
        urdf="bravo7_description/urdf/bravo7_no_ee.urdf",
        end_effector="contact_point",
        srdf="bravo7_description/srdf/bravo7_no_ee.srdf",
        description="Blueprint Lab Bravo 7 without end effector, 6 DoF",
    ),
    "finger_edu": RobotSpec(
        urdf="finger_edu_description/robots/finger_edu.urdf",
        end_effector="finger_tip_link",
        srdf="finger_edu_description/srdf/finger_edu.srdf",
        description="Open Dynamic Robot Initiative finger (edu), 3 DoF",
    ),
}
"""Fixed-base arms of example-robot-data that :func:`load_robot` knows, by name."""


def robot_names() -> list[str]:
    """Names accepted by :func:`load_robot`, sorted."""
    return sorted(ROBOTS)


def _spec(name: str) -> RobotSpec:
    try:
        return ROBOTS[name]
    except (KeyError, TypeError):
        raise ModelError(
            f"unknown robot {name!r}; available robots: {', '.join(robot_names())}"
        ) from None


@functools.lru_cache(maxsize=1)
def robots_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data package.

    Searched like ``example_robot_data.getModelPath``: ``<p>/../../../share/...`` for every
    ``p`` on ``sys.path`` (this finds the cmeel prefix), then ``<p>/cmeel.prefix/share/...``.
    """
    bases = [Path(p) for p in sys.path if p]
    candidates = [b.parent.parent.parent / _ROBOTS_SUBDIR for b in bases]
    candidates += [b / "cmeel.prefix" / _ROBOTS_SUBDIR for b in bases]
    candidates.append(Path(sys.prefix) / _ROBOTS_SUBDIR)
    for cand in candidates:
        if cand.is_dir():
            return cand.resolve()
    raise ModelError(
        "example-robot-data is not installed (no share/example-robot-data/robots folder "
        "found); install it with `pip install example-robot-data`"
    )


def package_dirs() -> list[str]:
    """Folders that resolve ``package://example-robot-data/robots/...`` mesh URIs."""
    return [str(robots_dir().parent.parent)]


def robot_urdf(name: str) -> Path:
    """Absolute path of the URDF of robot ``name``; ModelError if unknown or missing."""
    path = robots_dir() / _spec(name).urdf
    if not path.is_file():
        raise ModelError(
            f"robot {name!r}: URDF {path} is missing from the installed example-robot-data"
        )
    return path


def load_robot(name: str, /, **kwargs) -> Arm:
    """Load robot ``name`` of :data:`ROBOTS` as an :class:`arm_sqp.Arm`.

    Parameters
    ----------
    name : str
        One of :func:`robot_names`.
    **kwargs
        Passed to :meth:`arm_sqp.Arm.from_urdf`; they override the robot's defaults
        (``locked_joints``, ``end_effector``, ``package_dirs``, ``name``), e.g.
        ``armature=...`` or ``reference_configuration=...``.
    """
    spec = _spec(name)
    options = {
        "locked_joints": spec.locked_joints,
        "end_effector": spec.end_effector,
        "package_dirs": package_dirs(),
        "name": name,
    }
    options.update(kwargs)
    return Arm.from_urdf(robot_urdf(name), **options)
