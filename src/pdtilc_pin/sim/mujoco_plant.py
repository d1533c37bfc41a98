"""MuJoCo as the plant: the robot's URDF (or a user's MJCF) stepped by MuJoCo's own integrator.

The model is built from the very URDF text the controller's Pinocchio model came from
(:attr:`~pdtilc_pin.robot.Robot.urdf_xml`), with ``<visual>`` and ``<collision>`` removed (MuJoCo
need not read the meshes; the plant has no contacts), the joints that Pinocchio's reduced model
locked turned into fixed joints at their locked positions, joint limits and contacts switched off
(the Pinocchio plant has neither) and gravity copied. Or a user's MJCF, its joints matched to the
controller's by name. Per control period Tc, with h = Tc / substeps, MuJoCo takes ``substeps``
steps of its integrator (``mj_step``, timestep h) under the generalised force::

    qfrc_applied = τ + d̄,   d̄ = (d(t) + 4·d(t + h/2) + d(t + h)) / 6        (Simpson's mean over the step)

and adds the plant's own joint forces, which the controller never sees::

    f_p(q̇) = damping·q̇ + Coulomb friction (``frictionloss``, ≤ friction [N·m]),  M_p = M + diag(armature)

Payload and mass scale change the MuJoCo model as :func:`~pdtilc_pin.sim.plant.plant_robot` changes
Pinocchio's: every body's mass and rotational inertia × mass_scale, a point payload at the
end-effector frame (its placement in the last joint's frame) added to that joint's body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
from lxml import etree

from ..exceptions import ParameterError, RobotLoadError, UnknownJointError
from ..robot import Robot
from .plant import MUJOCO_INTEGRATORS, PeriodStep

__all__ = ["MuJoCoPlant", "mujoco_model_from_urdf"]

_INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
}
assert tuple(_INTEGRATORS) == MUJOCO_INTEGRATORS


def _urdf_for_mujoco(robot: Robot) -> str:
    """The robot's URDF without visuals and collisions, locked joints fixed where Pinocchio locked them."""
    root = etree.fromstring(robot.urdf_xml.encode("utf-8"))
    for link in root.iter("link"):
        for child in [c for c in link if c.tag in ("visual", "collision")]:
            link.remove(child)
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name not in robot.locked_joints:
            continue
        value = robot.locked_joints[name]
        kind = joint.get("type")
        origin = joint.find("origin")
        if origin is None:
            origin = etree.SubElement(joint, "origin")
        xyz = np.array([float(x) for x in origin.get("xyz", "0 0 0").split()])
        rot = pin.rpy.rpyToMatrix(*[float(x) for x in origin.get("rpy", "0 0 0").split()])
        axis_el = joint.find("axis")
        axis = np.array([float(x) for x in (axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0").split()])
        axis = axis / np.linalg.norm(axis)
        if kind in ("revolute", "continuous"):
            rot = rot @ pin.exp3(axis * value)
        elif kind == "prismatic":
            xyz = xyz + rot @ (axis * value)
        joint.set("type", "fixed")
        origin.set("xyz", " ".join(repr(float(x)) for x in xyz))
        origin.set("rpy", " ".join(repr(float(x)) for x in pin.rpy.matrixToRpy(rot)))
        for tag in ("axis", "limit", "dynamics", "mimic"):
            for el in joint.findall(tag):
                joint.remove(el)
    for el in root.findall("mujoco"):
        root.remove(el)
    extension = etree.SubElement(root, "mujoco")
    etree.SubElement(extension, "compiler", discardvisual="true", balanceinertia="false", fusestatic="true")
    return etree.tostring(root, encoding="unicode")


def mujoco_model_from_urdf(robot: Robot) -> mujoco.MjModel:
    """MuJoCo's model of the robot's URDF (visuals and collisions dropped, locked joints fixed)."""
    try:
        return mujoco.MjModel.from_xml_string(_urdf_for_mujoco(robot))
    except ValueError as err:
        raise RobotLoadError(f"MuJoCo could not load the URDF of robot {robot.name!r}: {err}") from err


def _mujoco_model_from_mjcf(path: Path) -> mujoco.MjModel:
    if not path.is_file():
        raise RobotLoadError(f"MuJoCo model file not found: {str(path)!r}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise RobotLoadError(f"MuJoCo could not load {str(path)!r}: {err}") from err


def _add_point_mass(model: mujoco.MjModel, body: int, mass: float, point: np.ndarray) -> None:
    """Add a point mass at ``point`` (body frame) to a body: new mass, centre of mass and principal inertia."""
    m1 = float(model.body_mass[body])
    c1 = np.array(model.body_ipos[body], dtype=float)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.array(model.body_iquat[body], dtype=float))
    r = rot.reshape(3, 3)
    inertia = r @ np.diag(model.body_inertia[body]) @ r.T  # about c1, body axes
    total = m1 + mass
    c = (m1 * c1 + mass * point) / total

    def shift(m: float, p: np.ndarray) -> np.ndarray:
        d = p - c
        return m * (float(d @ d) * np.eye(3) - np.outer(d, d))

    full = inertia + shift(m1, c1) + shift(mass, point)
    eig, vec = np.linalg.eigh(0.5 * (full + full.T))
    if np.linalg.det(vec) < 0:
        vec[:, 0] = -vec[:, 0]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(vec).reshape(9))
    model.body_mass[body] = total
    model.body_ipos[body] = c
    model.body_iquat[body] = quat
    model.body_inertia[body] = np.maximum(eig, 0.0)


@dataclass(eq=False)
class MuJoCoPlant:
    """A MuJoCo model as the plant (see the module docstring); joints in the controller's order.

    Attributes:
        model: the MuJoCo model (its timestep is set per trial to Tc / substeps).
        name: a label; joint_names: the controller's joints, as matched in ``model``.
        qpos, dof: each joint's address in MuJoCo's qpos and qvel.

    """

    model: mujoco.MjModel
    name: str
    joint_names: tuple[str, ...]
    qpos: np.ndarray
    dof: np.ndarray
    integrator: str = "RK4"
    _mass: float = field(default=0.0, repr=False)
    engine = "mujoco"

    @classmethod
    def from_robot(
        cls,
        robot: Robot,
        *,
        mjcf: str | Path | None = None,
        friction: np.ndarray | float = 0.0,
        damping: np.ndarray | float = 0.0,
        armature: np.ndarray | float = 0.0,
        payload: float = 0.0,
        mass_scale: float = 1.0,
        integrator: str = "RK4",
    ) -> MuJoCoPlant:
        """The plant of ``robot`` (the controller's model): its URDF in MuJoCo, or the MJCF file ``mjcf``."""
        if integrator not in _INTEGRATORS:
            raise ParameterError(f"plant integrator must be one of {MUJOCO_INTEGRATORS}, got {integrator!r}")
        if not (math.isfinite(payload) and payload >= 0):
            raise ParameterError(f"plant payload must be >= 0 [kg], got {payload!r}")
        if not (math.isfinite(mass_scale) and mass_scale > 0):
            raise ParameterError(f"plant mass_scale must be > 0, got {mass_scale!r}")
        model = mujoco_model_from_urdf(robot) if mjcf is None else _mujoco_model_from_mjcf(Path(mjcf))
        names = tuple(robot.joint_names)
        ids = []
        for name in names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                known = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
                raise UnknownJointError(
                    f"the MuJoCo model has no joint {name!r} of robot {robot.name!r}; its joints are {known}"
                )
            if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ParameterError(f"MuJoCo joint {name!r} must be a hinge or a slide joint")
            ids.append(jid)
        if model.nv != len(ids):
            extra = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt) if j not in ids]
            raise ParameterError(
                f"the MuJoCo model has {model.nv} degrees of freedom; robot {robot.name!r} has {len(ids)} joints "
                f"(joints not in the robot: {extra}; lock or remove them)"
            )
        qpos = np.array([model.jnt_qposadr[j] for j in ids], dtype=int)
        dof = np.array([model.jnt_dofadr[j] for j in ids], dtype=int)
        model.opt.gravity[:] = np.asarray(robot.model.gravity.linear, dtype=float)
        model.opt.integrator = _INTEGRATORS[integrator]
        model.opt.disableflags |= int(
            mujoco.mjtDisableBit.mjDSBL_LIMIT
            | mujoco.mjtDisableBit.mjDSBL_CONTACT
            | mujoco.mjtDisableBit.mjDSBL_AUTORESET
        )
        model.dof_frictionloss[dof] = friction
        model.dof_damping[dof] = damping
        model.dof_armature[dof] = armature
        if mass_scale != 1.0:
            model.body_mass[:] *= mass_scale
            model.body_inertia[:] *= mass_scale
        if payload > 0.0:
            frame = robot.model.frames[robot.frame_id(robot.end_effector_frame())]
            joint_name = robot.model.names[frame.parentJoint]
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
            _add_point_mass(model, int(model.jnt_bodyid[jid]), payload, np.array(frame.placement.translation))
        data = mujoco.MjData(model)
        mujoco.mj_setConst(model, data)
        moving = [b for b in range(1, model.nbody) if model.body_weldid[b] != 0]
        return cls(
            model=model,
            name=f"{robot.name} (MuJoCo)",
            joint_names=names,
            qpos=qpos,
            dof=dof,
            integrator=integrator,
            _mass=float(sum(model.body_mass[b] for b in moving)),
        )

    @property
    def nv(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def total_mass(self) -> float:
        """Mass of the moving bodies [kg]."""
        return self._mass

    def dynamics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M(q), bias forces h(q, q̇)) of the plant in the controller's joint order (``mj_fullM``, ``qfrc_bias``)."""
        data = mujoco.MjData(self.model)
        data.qpos[self.qpos] = q
        data.qvel[self.dof] = v
        mujoco.mj_forward(self.model, data)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, data, full)
        return full[np.ix_(self.dof, self.dof)], np.array(data.qfrc_bias[self.dof])

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of the MuJoCo model (``mj_fullM``, armature included) [kg·m²]."""
        return self.dynamics(q, np.zeros(self.nv))[0]

    def start_trial(self, period: float, substeps: int) -> PeriodStep:
        """``substeps`` MuJoCo steps of h = Tc / substeps per period, under τ + Simpson's mean of d."""
        model = self.model
        model.opt.timestep = period / substeps  # the same value for every trial of a run
        data = mujoco.MjData(model)
        qpos, dof = self.qpos, self.dof

        def advance(q: np.ndarray, v: np.ndarray, tau: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            data.qpos[qpos] = q
            data.qvel[dof] = v
            for s in range(substeps):
                k = 2 * s
                data.qfrc_applied[dof] = tau + (d[k] + 4.0 * d[k + 1] + d[k + 2]) / 6.0
                mujoco.mj_step(model, data)
            return np.array(data.qpos[qpos]), np.array(data.qvel[dof])

        return advance
