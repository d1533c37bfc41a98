"""Where the shipped URDFs and example-robot-data's robots live on disk."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

__all__ = [
    "EXAMPLE_ROBOTS",
    "SHIPPED_ROBOTS",
    "ExampleRobot",
    "example_robot_data_dir",
    "shipped_urdf",
]

SHIPPED_ROBOTS: dict[str, str] = {"two_link": "two_link_arm.urdf"}
"""Shipped robot name → file name inside the packaged ``urdf`` folder."""


@dataclass(frozen=True)
class ExampleRobot:
    """A fixed-base arm of example-robot-data.

    Attributes:
        path: URDF path relative to the data folder's ``robots/`` directory.
        gripper_joints: joints locked by default (grippers, fingers).

    """

    path: str
    gripper_joints: tuple[str, ...] = field(default_factory=tuple)


EXAMPLE_ROBOTS: dict[str, ExampleRobot] = {
    "ur3": ExampleRobot("ur_description/urdf/ur3_robot.urdf"),
    "ur5": ExampleRobot("ur_description/urdf/ur5_robot.urdf"),
    "ur10": ExampleRobot("ur_description/urdf/ur10_robot.urdf"),
    "panda": ExampleRobot("panda_description/urdf/panda.urdf", ("panda_finger_joint1", "panda_finger_joint2")),
    "kinova": ExampleRobot("kinova_description/robots/kinova.urdf"),
    "z1": ExampleRobot("z1_description/urdf/z1.urdf", ("jointGripper",)),
    "xarm7": ExampleRobot("xarm_description/urdf/xarm7.urdf"),
    "so101": ExampleRobot("so_arm_description/urdf/so101.urdf", ("gripper",)),
    "asr_twodof": ExampleRobot("asr_twodof_description/urdf/TwoDofs.urdf"),
    "finger_edu": ExampleRobot("finger_edu_description/robots/finger_edu.urdf"),
}
"""example-robot-data arm name → where its URDF is and which joints are grippers.

so100 is left out: its gripper joint and link share a name, and Pinocchio 4.1's
reduced-model builder refuses it ("Several frames match the filter")."""


def shipped_urdf(name: str) -> Path:
    """Path of a shipped URDF, in the installed wheel or, from a checkout, in ``urdf/``."""
    filename = SHIPPED_ROBOTS[name]
    packaged = resources.files("pdtilc_pin") / "urdf" / filename
    if packaged.is_file():
        return Path(str(packaged))
    # Running from a source checkout without an install: the top-level urdf/ folder.
    return Path(__file__).resolve().parents[2] / "urdf" / filename


def example_robot_data_dir() -> Path | None:
    """The installed ``share/example-robot-data`` folder, or None when not installed.

    example-robot-data ships no Python module; its files lie under the ``cmeel.prefix``
    folder of whichever site-packages directory pip installed it into.
    """
    candidates = [Path(p) for p in sys.path if p]
    candidates.append(Path(sys.prefix) / "lib")
    for base in candidates:
        share = base / "cmeel.prefix" / "share" / "example-robot-data"
        if (share / "robots").is_dir():
            return share
    for share_root in (Path(sys.prefix) / "share", Path("/usr/share"), Path("/opt/openrobots/share")):
        if (share_root / "example-robot-data" / "robots").is_dir():
            return share_root / "example-robot-data"
    return None
