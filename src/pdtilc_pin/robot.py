"""Loading a URDF arm into Pinocchio, and the :class:`Robot` dynamics wrapper.

Every arm is ``M(q)·q̈ + h(q, q̇) = τ`` with ``h = C(q, q̇)·q̇ + g(q)``. Pinocchio's
CRBA, RNEA and ABA give M, h and q̈; in the paper's notation f(x) = −M⁻¹·h and
B = M⁻¹(q).
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from ._validation import as_vector
from .exceptions import (
    DegenerateLimitsWarning,
    MissingInertiaError,
    NoActuatedJointError,
    ParameterError,
    RobotFileNotFoundError,
    RobotLoadError,
    ShapeError,
    UnknownJointError,
    UnknownRobotError,
    UnsupportedJointError,
    URDFParseError,
)
from .resources import EXAMPLE_ROBOTS, SHIPPED_ROBOTS, example_robot_data_dir, shipped_urdf
from .urdf_check import check_numeric_attributes

__all__ = ["Robot", "available_robots", "load_robot"]

# A continuous joint becomes a revolute one with these limits, then reported as ±inf.
_UNBOUNDED = 1.0e9  # [rad]
_SUPPORTED_JOINTS = (
    "JointModelRX",
    "JointModelRY",
    "JointModelRZ",
    "JointModelRevoluteUnaligned",
    "JointModelPX",
    "JointModelPY",
    "JointModelPZ",
    "JointModelPrismaticUnaligned",
)


@dataclass(eq=False)
class Robot:
    """A fixed-base arm with one-DoF joints: Pinocchio model and data, plus its origin.

    Attributes:
        model: the (possibly reduced) Pinocchio model; nq = nv.
        data: a Pinocchio data object for ``model``.
        name: a short name (the shipped or example-robot-data name, or the URDF's).
        urdf_xml: the URDF text the model was built from (continuous joints rewritten).
        urdf_path: the file it came from, or None for an XML string.
        package_dirs: folders that ``package://`` URIs resolve against.
        locked_joints: joint name → position [rad or m] of the joints removed.

    """

    model: pin.Model
    data: pin.Data
    name: str
    urdf_xml: str
    urdf_path: Path | None = None
    package_dirs: tuple[Path, ...] = ()
    locked_joints: dict[str, float] = field(default_factory=dict)
    continuous_joints: tuple[str, ...] = ()

    @property
    def nq(self) -> int:
        """Number of configuration variables (= nv: one-DoF joints only)."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of velocity variables, i.e. of actuated joints."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        """Names of the actuated joints, in q order."""
        return [str(n) for n in list(self.model.names)[1:]]

    @property
    def total_mass(self) -> float:
        """Mass of all bodies of the model [kg]."""
        return float(pin.computeTotalMass(self.model))

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint positions [rad or m]; ±inf for continuous joints."""
        lower = np.array(self.model.lowerPositionLimit, dtype=float)
        upper = np.array(self.model.upperPositionLimit, dtype=float)
        for name in self.continuous_joints:
            if name in self.joint_names:
                i = self.joint_names.index(name)
                lower[i], upper[i] = -math.inf, math.inf
        return lower, upper

    @property
    def velocity_limits(self) -> np.ndarray:
        """Joint speed limits [rad/s or m/s] from the URDF (inf where absent)."""
        return _missing_as_inf(np.array(self.model.velocityLimit, dtype=float))

    @property
    def effort_limits(self) -> np.ndarray:
        """Joint effort limits [N·m or N] from the URDF (inf where absent)."""
        return _missing_as_inf(np.array(self.model.effortLimit, dtype=float))

    @property
    def gravity(self) -> np.ndarray:
        """Gravity vector of the model [m/s²]."""
        return np.array(self.model.gravity.linear, dtype=float)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (zeros for one-DoF joints)."""
        return np.array(pin.neutral(self.model), dtype=float)

    def _q(self, q: object) -> np.ndarray:
        return as_vector(q, self.nq, "q")

    def _v(self, v: object, name: str = "v") -> np.ndarray:
        return as_vector(v, self.nv, name)

    def mass_matrix(self, q: object) -> np.ndarray:
        """Joint-space inertia M(q) [kg·m²], full and symmetric (CRBA fills one triangle)."""
        m = np.array(pin.crba(self.model, self.data, self._q(q)), dtype=float)
        return np.triu(m) + np.triu(m, 1).T

    def inverse_mass_matrix(self, q: object) -> np.ndarray:
        """M(q)⁻¹ [1/(kg·m²)], full and symmetric; the paper's B(t)."""
        minv = np.array(pin.computeMinverse(self.model, self.data, self._q(q)), dtype=float)
        return np.triu(minv) + np.triu(minv, 1).T

    def nonlinear_effects(self, q: object, v: object) -> np.ndarray:
        """h(q, q̇) = C(q, q̇)·q̇ + g(q) [N·m]."""
        return np.array(pin.nonLinearEffects(self.model, self.data, self._q(q), self._v(v)))

    def gravity_torque(self, q: object) -> np.ndarray:
        """g(q) [N·m]."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, self._q(q)))

    def coriolis_matrix(self, q: object, v: object) -> np.ndarray:
        """C(q, q̇) [kg·m²/s] in Pinocchio's convention (Ṁ − 2C skew-symmetric)."""
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, self._q(q), self._v(v)))

    def forward_dynamics(self, q: object, v: object, tau: object) -> np.ndarray:
        """q̈ = M⁻¹·(τ − h) by ABA [rad/s²]."""
        return np.array(pin.aba(self.model, self.data, self._q(q), self._v(v), self._v(tau, "tau")))

    def inverse_dynamics(self, q: object, v: object, a: object) -> np.ndarray:
        """τ = M·q̈ + h by RNEA [N·m]."""
        return np.array(pin.rnea(self.model, self.data, self._q(q), self._v(v), self._v(a, "a")))

    def drift(self, q: object, v: object) -> np.ndarray:
        """The paper's f(x) = −M⁻¹·h = aba(q, q̇, 0) [rad/s²]."""
        return self.forward_dynamics(q, v, np.zeros(self.nv))

    def frame_names(self) -> list[str]:
        """Names of all frames (links, joints, fixed frames)."""
        return [f.name for f in self.model.frames]

    def end_effector_frame(self) -> str:
        """The deepest body frame of the kinematic chain (the last one on ties)."""
        frames = list(self.model.frames)
        bodies = [i for i, f in enumerate(frames) if f.type == pin.FrameType.BODY]
        if not bodies:
            return str(frames[-1].name)
        best = max(bodies, key=lambda i: (_depth(self.model, frames[i].parentJoint), i))
        return str(frames[best].name)

    def frame_id(self, frame: str) -> int:
        """Index of the frame named ``frame`` (the last one where names repeat)."""
        names = self.frame_names()
        if frame not in names:
            raise UnknownJointError(f"unknown frame {frame!r}; frames are {names}")
        return len(names) - 1 - names[::-1].index(frame)

    def frame_placement(self, q: object, frame: str) -> np.ndarray:
        """World pose of ``frame`` at configuration q, as a 4×4 homogeneous matrix [m]."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return np.array(self.data.oMf[fid].homogeneous)

    def __repr__(self) -> str:
        return f"Robot(name={self.name!r}, nv={self.nv}, joints={self.joint_names})"


def _depth(model: pin.Model, joint_id: int) -> int:
    depth = 0
    while joint_id > 0:
        joint_id = model.parents[joint_id]
        depth += 1
    return depth


def _missing_as_inf(limits: np.ndarray) -> np.ndarray:
    # Pinocchio stores an absent URDF limit as 0 or as the float maximum.
    out = limits.copy()
    out[(out <= 0.0) | (out >= 1e300)] = math.inf
    return out


def available_robots() -> list[str]:
    """Names ``load_robot`` accepts: shipped arms, then installed example-robot-data arms."""
    names = list(SHIPPED_ROBOTS)
    erd = example_robot_data_dir()
    if erd is not None:
        names += [n for n, spec in EXAMPLE_ROBOTS.items() if (erd / "robots" / spec.path).is_file()]
    return names


def load_robot(
    source: str | Path,
    *,
    locked_joints: Mapping[str, float] | Iterable[str] | None = None,
    gravity: Sequence[float] | None = None,
) -> Robot:
    """Load a fixed-base arm with one-DoF joints.

    Args:
        source: a ``.urdf`` path, a URDF XML string, the shipped name ``"two_link"``, or
            an example-robot-data name such as ``"ur5"`` or ``"panda"``
            (see :func:`available_robots`).
        locked_joints: joints to remove with Pinocchio's reduced model, either names
            (locked at the neutral position) or a mapping name → position. ``None``
            locks the grippers of a named example-robot-data arm (Panda's fingers) and
            nothing otherwise; pass ``[]`` to keep every joint.
        gravity: gravity vector [m/s²]; default (0, 0, −9.81).

    Raises:
        RobotFileNotFoundError: the path does not exist.
        URDFParseError: malformed XML (with the parser's line), a file that is not UTF-8, a numeric
            attribute of an inertial, joint, axis, limit or dynamics element that is not a number
            (see :mod:`pdtilc_pin.urdf_check`), or a URDF Pinocchio refuses.
        UnknownRobotError: a name that is not a known robot (the message lists them).
        UnsupportedJointError: a floating base or a multi-DoF joint.
        UnknownJointError: a locked joint the model does not have (the message lists them).
        NoActuatedJointError: nothing left to control.
        UnsupportedJointError: a ``<mimic>`` joint that is not locked (it is not an independent joint).
        MissingInertiaError: an actuated joint that moves no mass (links without ``<inertial>``),
            or a non-finite mass, inertia or joint placement.
        ParameterError: a non-finite gravity.

    """
    name, xml, path, package_dirs, default_locks = _resolve_source(source)
    xml, continuous = _rewrite_continuous(xml, origin=str(path or "URDF string"))
    try:
        model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as err:
        raise URDFParseError(f"Pinocchio could not build a model from {path or 'the URDF string'}: {err}") from err
    _check_joints(model, name)
    if locked_joints is None:
        locked_joints = default_locks
    locks = _lock_positions(model, locked_joints)
    _refuse_free_mimics(xml, locks, name)
    if locks:
        q_ref = np.array(pin.neutral(model), dtype=float)
        ids = []
        for joint, value in locks.items():
            jid = model.getJointId(joint)
            q_ref[model.joints[jid].idx_q] = value
            ids.append(jid)
        try:
            model = pin.buildReducedModel(model, ids, q_ref)
        except (RuntimeError, ValueError) as err:
            raise RobotLoadError(f"Pinocchio could not lock joints {sorted(locks)} of {name!r}: {err}") from err
    if model.nv == 0:
        raise NoActuatedJointError(
            f"robot {name!r} has no actuated joint left"
            + (f" after locking {sorted(locks)}" if locks else "")
            + "; a URDF needs at least one revolute, continuous or prismatic joint"
        )
    if gravity is not None:
        g = as_vector(gravity, 3, "gravity")
        if not np.all(np.isfinite(g)):
            raise ParameterError(f"gravity must be 3 finite numbers [m/s²], got {g.tolist()}")
        model.gravity.linear = g
    _check_inertia(model, name, xml)
    return Robot(
        model=model,
        data=model.createData(),
        name=name,
        urdf_xml=xml,
        urdf_path=path,
        package_dirs=package_dirs,
        locked_joints=locks,
        continuous_joints=tuple(continuous),
    )


def _resolve_source(
    source: str | Path,
) -> tuple[str, str, Path | None, tuple[Path, ...], tuple[str, ...]]:
    """(name, xml, path, package_dirs, default locked joints) for any accepted source."""
    if isinstance(source, str) and source.lstrip().startswith("<"):
        return "urdf_string", source, None, (), ()
    if isinstance(source, str) and source in SHIPPED_ROBOTS:
        path = shipped_urdf(source)
        return source, _read(path), path, (path.parent,), ()
    if isinstance(source, str) and source in EXAMPLE_ROBOTS:
        erd = example_robot_data_dir()
        if erd is None:
            raise UnknownRobotError(
                f"robot {source!r} comes from example-robot-data, which is not installed; "
                "run `pip install example-robot-data`"
            )
        spec = EXAMPLE_ROBOTS[source]
        path = erd / "robots" / spec.path
        # package://example-robot-data/robots/... resolves against share/.
        return source, _read(path), path, (erd.parent,), spec.gripper_joints
    path = Path(source)
    looks_like_path = isinstance(source, Path) or path.suffix.lower() in {".urdf", ".xml"} or "/" in str(source)
    if not looks_like_path:
        raise UnknownRobotError(
            f"unknown robot {str(source)!r}; valid names are {available_robots()}, "
            "or pass a path to a .urdf file or a URDF XML string"
        )
    if not path.is_file():
        raise RobotFileNotFoundError(f"URDF file not found: {str(path)!r} (resolved to {path.resolve()})")
    return path.stem, _read(path), path, _package_dirs_for(path), ()


def _package_dirs_for(path: Path) -> tuple[Path, ...]:
    """Folders that ``package://NAME/...`` in a URDF file may resolve against.

    The file's folder and its ancestors (a package is usually two or three levels up),
    ROS_PACKAGE_PATH, and the installed example-robot-data share folder.
    """
    resolved = path.resolve()
    dirs = [resolved.parent, *list(resolved.parents)[1:4]]
    dirs += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    erd = example_robot_data_dir()
    if erd is not None:
        dirs.append(erd.parent)
    return tuple(dict.fromkeys(dirs))


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise RobotFileNotFoundError(f"cannot read URDF file {str(path)!r}: {err}") from err
    except UnicodeDecodeError as err:
        raise URDFParseError(
            f"URDF file {str(path)!r} is not UTF-8 text: byte {err.object[err.start]:#04x} at offset {err.start} "
            "(save it as UTF-8)"
        ) from err


def _rewrite_continuous(xml: str, *, origin: str) -> tuple[str, list[str]]:
    """Turn ``continuous`` joints into unbounded ``revolute`` ones, so that nq = nv.

    Pinocchio maps a continuous joint to a (cos, sin) pair; as a revolute joint q stays
    an angle. Malformed XML is reported with the parser's line number.
    """
    try:
        root = etree.fromstring(xml.encode("utf-8"))
    except etree.XMLSyntaxError as err:
        raise URDFParseError(f"malformed URDF XML in {origin}, line {err.lineno}: {err.msg}") from err
    if root.tag != "robot":
        raise URDFParseError(f"{origin} is XML but not a URDF: its root element is <{root.tag}>, not <robot>")
    check_numeric_attributes(root, origin)
    continuous = []
    for joint in root.iter("joint"):
        if joint.get("type") != "continuous":
            continue
        continuous.append(joint.get("name", "?"))
        joint.set("type", "revolute")
        limit = joint.find("limit")
        if limit is None:
            limit = etree.SubElement(joint, "limit")
        limit.set("lower", repr(-_UNBOUNDED))
        limit.set("upper", repr(_UNBOUNDED))
        limit.set("effort", limit.get("effort", "0"))
        limit.set("velocity", limit.get("velocity", "0"))
    if not continuous:
        return xml, []
    return etree.tostring(root, encoding="unicode"), continuous


def _check_joints(model: pin.Model, name: str) -> None:
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        shortname = joint.shortname()
        if joint.nq != 1 or joint.nv != 1 or shortname not in _SUPPORTED_JOINTS:
            kind = "a floating base" if "FreeFlyer" in shortname else f"a multi-DoF joint ({shortname})"
            raise UnsupportedJointError(
                f"robot {name!r}: joint {model.names[jid]!r} is {kind}; only fixed-base arms with "
                "one-DoF revolute, continuous or prismatic joints are supported"
            )


def _lock_positions(model: pin.Model, locked: Mapping[str, float] | Iterable[str]) -> dict[str, float]:
    names = [str(n) for n in list(model.names)[1:]]
    if isinstance(locked, Mapping):
        items = {str(k): float(v) for k, v in locked.items()}
    elif isinstance(locked, str):
        raise ShapeError(f"locked_joints must be a list of names or a mapping, got the string {locked!r}")
    else:
        items = {str(k): 0.0 for k in locked}
    for joint in items:
        if joint not in names:
            raise UnknownJointError(f"cannot lock unknown joint {joint!r}; the joints are {names}")
    return items


def _refuse_free_mimics(xml: str, locks: Mapping[str, float], name: str) -> None:
    """A ``<mimic>`` joint follows another one (q = multiplier·q_leader + offset): refuse it unless it is locked."""
    root = etree.fromstring(xml.encode("utf-8"))
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        joint_name = joint.get("name", "?")
        if mimic is None or joint_name in locks or joint.get("type") == "fixed":
            continue
        raise UnsupportedJointError(
            f"robot {name!r}: joint {joint_name!r} mimics joint {mimic.get('joint')!r} "
            f"(multiplier {mimic.get('multiplier', '1')}, offset {mimic.get('offset', '0')}); pdtilc_pin controls "
            f"independent joints only: lock it (locked_joints=[{joint_name!r}]) or remove its <mimic>"
        )


def _check_inertia(model: pin.Model, name: str, xml: str) -> None:
    """Every actuated joint must move some mass: M(q) > 0 needs M_jj > 0 (finite inertias and placements first)."""
    for jid in range(1, model.njoints):
        placement = model.jointPlacements[jid]
        inertia = model.inertias[jid]
        values = np.concatenate(
            [placement.translation, placement.rotation.ravel(), [inertia.mass], inertia.lever, inertia.inertia.ravel()]
        )
        if not np.all(np.isfinite(values)):
            raise MissingInertiaError(
                f"robot {name!r}: joint {model.names[jid]!r} or the link it moves has a non-finite origin, mass "
                "or inertia in the URDF"
            )
    q = np.array(pin.neutral(model), dtype=float)
    m = np.array(pin.crba(model, pin.Data(model), q), dtype=float)
    m = np.triu(m) + np.triu(m, 1).T
    diag = np.diag(m)
    scale = max(1.0, float(np.abs(diag).max(initial=0.0)))
    bare = _links_without_inertial(xml)
    hint = f"links without <inertial> or with zero mass: {bare or 'none (their inertias are zero)'}"
    for j in np.flatnonzero(~(diag > 1e-12 * scale)):
        joint = str(model.names[int(j) + 1])
        raise MissingInertiaError(
            f"robot {name!r}: joint {joint!r} moves no mass or inertia about its axis, so M(q) is singular; "
            f"{hint}; give the links it moves an <inertial> with mass > 0, or lock the joint "
            f"(locked_joints=[{joint!r}])"
        )
    eig = np.linalg.eigvalsh(m)
    if not eig.min() > 1e-12 * max(1.0, float(eig.max())):
        raise MissingInertiaError(
            f"robot {name!r}: M(q) is singular at the neutral configuration (eigenvalues {eig.tolist()}): the "
            f"links' masses and inertias do not give every joint its own inertia; {hint}"
        )


def _links_without_inertial(xml: str) -> list[str]:
    root = etree.fromstring(xml.encode("utf-8"))
    names = []
    for link in root.iter("link"):
        mass = link.find("inertial/mass")
        try:
            massless = mass is None or not float(mass.get("value", "0")) > 0.0
        except ValueError:
            massless = True
        if massless:
            names.append(str(link.get("name", "?")))
    return names


# -- joint limits, with stand-ins where the URDF says nothing (used for the defaults) ----------

UNBOUNDED_RANGE = 2.0 * math.pi  # [rad], the range used for a continuous joint
UNKNOWN_VELOCITY = 2.0  # [rad/s], used where the URDF gives no velocity limit


def degenerate_limits(robot: Robot) -> tuple[list[str], list[str]]:
    """Joints whose URDF limits say nothing: (lower = upper position limits, zero velocity limits).

    Some exporters write ``lower = upper = 0`` and ``velocity = 0`` for "no limit" (e.g.
    example-robot-data's ``double_pendulum``); a missing ``velocity`` attribute also reads as 0.
    """
    lower, upper = robot.position_limits
    flat = np.isfinite(lower) & np.isfinite(upper) & (upper <= lower)
    still = np.array(robot.model.velocityLimit, dtype=float) == 0.0
    names = robot.joint_names
    return [names[i] for i in np.flatnonzero(flat)], [names[i] for i in np.flatnonzero(still)]


def _warn_degenerate(robot: Robot, position: bool) -> None:
    flat, still = degenerate_limits(robot)
    if position and flat:
        message = (
            f"robot {robot.name!r}: joints {flat} have lower = upper position limits in the URDF; "
            f"treating them as unbounded: the defaults use a ±π rad range around 0 and the reference "
            "limit check skips them"
        )
    elif not position and still:
        message = (
            f"robot {robot.name!r}: joints {still} have a zero (or missing) velocity limit in the URDF; "
            f"the defaults assume {UNKNOWN_VELOCITY:g} rad/s and the reference limit check skips them"
        )
    else:
        return
    # One warning per robot and kind: Python's default filter shows a repeated message once.
    warnings.warn(DegenerateLimitsWarning(message), stacklevel=2)


def joint_ranges(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, range) with ±π around 0 standing in for unbounded joints.

    Joints with lower = upper in the URDF (see :func:`degenerate_limits`) count as
    unbounded too, with a :class:`~pdtilc_pin.exceptions.DegenerateLimitsWarning`.
    """
    lower, upper = robot.position_limits
    flat = np.isfinite(lower) & np.isfinite(upper) & (upper <= lower)
    if flat.any():
        _warn_degenerate(robot, position=True)
        lower, upper = np.where(flat, -np.inf, lower), np.where(flat, np.inf, upper)
    lower = np.where(np.isfinite(lower), lower, -UNBOUNDED_RANGE / 2)
    upper = np.where(np.isfinite(upper), upper, UNBOUNDED_RANGE / 2)
    return lower, upper, upper - lower


def home_configuration(robot: Robot) -> np.ndarray:
    """Mid-range of every joint [rad or m]."""
    lower, upper, _ = joint_ranges(robot)
    return 0.5 * (lower + upper)


def velocity_limits(robot: Robot) -> np.ndarray:
    """URDF velocity limits, with a modest stand-in where none (or 0) is given [rad/s], with a warning for 0."""
    vel = robot.velocity_limits
    if (np.array(robot.model.velocityLimit, dtype=float) == 0.0).any():
        _warn_degenerate(robot, position=False)
    return np.where(np.isfinite(vel), vel, UNKNOWN_VELOCITY)
