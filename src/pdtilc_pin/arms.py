"""The paper's planar 2-DOF arm (Table 1): URDF generator and closed-form model.

The arm moves in the vertical x–z plane (gravity along −z). Both joints turn about
−y, so a positive angle lifts the link and angles are measured from the horizontal,
as in the paper. Its dynamics are the textbook (Spong) form, which corrects the
typos of the paper's printed D and C (see docs/paper.md)::

    D11 = m1·lc1² + m2·(l1² + lc2² + 2·l1·lc2·cos q2) + I1 + I2      [kg·m²]
    D12 = D21 = m2·(lc2² + l1·lc2·cos q2) + I2
    D22 = m2·lc2² + I2
    hc  = −m2·l1·lc2·sin q2
    C   = [[hc·q̇2, hc·(q̇1+q̇2)], [−hc·q̇1, 0]]
    g1  = (m1·lc1 + m2·l1)·g·cos q1 + m2·lc2·g·cos(q1+q2)             [N·m]
    g2  = m2·lc2·g·cos(q1+q2)

A payload (point mass at the tip of link 2) is folded into link 2's mass, centre
of mass and inertia, so the same closed form holds for every variant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import yourdfpy
from lxml import etree

from ._validation import as_vector
from .exceptions import ParameterError

__all__ = ["TwoLinkArm"]

# Revolute limits wide enough for the paper's initial states (|q| ≤ 5 rad) and the
# transients that follow; the simulator does not enforce them.
_POSITION_LIMIT = 4.0 * math.pi  # [rad]
_VELOCITY_LIMIT = 50.0  # [rad/s]
_EFFORT_LIMIT = 1.0e4  # [N·m]
_LINK_RADIUS = 0.04  # [m], drawing only


@dataclass(frozen=True)
class TwoLinkArm:
    """Parameters of the paper's planar arm, with its closed-form dynamics.

    Attributes:
        m1, m2: link masses [kg].
        l1, l2: link lengths [m].
        lc1, lc2: distance from each joint to its link's centre of mass [m].
        I1, I2: link inertia about its centre of mass, about the joint axis [kg·m²].
        g: gravitational acceleration [m/s²].
        payload: point mass at the tip of link 2 [kg] (0 for the paper's arm).

    """

    m1: float = 10.0
    m2: float = 5.0
    l1: float = 1.0
    l2: float = 0.5
    lc1: float = 0.5
    lc2: float = 0.25
    I1: float = 0.83  # noqa: N815 (the paper's name)
    I2: float = 0.30  # noqa: N815
    g: float = 9.81
    payload: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(f"TwoLinkArm.{f.name} must be a finite number, got {value!r}")
        for name in ("m1", "m2", "l1", "l2", "I1", "I2"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"TwoLinkArm.{name} must be > 0, got {getattr(self, name)!r}")
        if self.g < 0.0 or self.payload < 0.0:
            raise ParameterError(f"TwoLinkArm.g and .payload must be >= 0, got g={self.g!r}, payload={self.payload!r}")
        if not 0.0 <= self.lc1 <= self.l1:
            raise ParameterError(f"TwoLinkArm.lc1 must lie in [0, l1={self.l1}], got {self.lc1!r}")
        if not 0.0 <= self.lc2 <= self.l2:
            raise ParameterError(f"TwoLinkArm.lc2 must lie in [0, l2={self.l2}], got {self.lc2!r}")

    @classmethod
    def paper(cls) -> TwoLinkArm:
        """The arm of the paper's Table 1."""
        return cls()

    def variant(self, **changes: float) -> TwoLinkArm:
        """A copy with some parameters changed, e.g. ``arm.variant(m2=8.0)``."""
        return replace(self, **changes)

    # -- effective link 2 (payload folded in) -------------------------------------
    @property
    def link2_mass(self) -> float:
        """Mass of link 2 with the payload [kg]."""
        return self.m2 + self.payload

    @property
    def link2_com(self) -> float:
        """Distance from joint 2 to the centre of mass of link 2 with payload [m]."""
        return (self.m2 * self.lc2 + self.payload * self.l2) / self.link2_mass

    @property
    def link2_inertia(self) -> float:
        """Inertia of link 2 with payload about its centre of mass [kg·m²]."""
        c = self.link2_com
        return self.I2 + self.m2 * (self.lc2 - c) ** 2 + self.payload * (self.l2 - c) ** 2

    @property
    def total_mass(self) -> float:
        """Mass of all moving bodies [kg]."""
        return self.m1 + self.m2 + self.payload

    # -- closed-form dynamics -----------------------------------------------------
    def mass_matrix(self, q: np.typing.ArrayLike) -> np.ndarray:
        """Inertia matrix D(q) [kg·m²], symmetric positive definite."""
        q = as_vector(q, 2, "q")
        m2, lc2, i2 = self.link2_mass, self.link2_com, self.link2_inertia
        c2 = math.cos(q[1])
        d11 = self.m1 * self.lc1**2 + m2 * (self.l1**2 + lc2**2 + 2 * self.l1 * lc2 * c2)
        d11 += self.I1 + i2
        d12 = m2 * (lc2**2 + self.l1 * lc2 * c2) + i2
        d22 = m2 * lc2**2 + i2
        return np.array([[d11, d12], [d12, d22]])

    def coriolis_matrix(self, q: np.typing.ArrayLike, v: np.typing.ArrayLike) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q̇) [kg·m²/s], with Ḋ − 2C skew-symmetric."""
        q = as_vector(q, 2, "q")
        v = as_vector(v, 2, "v")
        hc = -self.link2_mass * self.l1 * self.link2_com * math.sin(q[1])
        return np.array([[hc * v[1], hc * (v[0] + v[1])], [-hc * v[0], 0.0]])

    def gravity_torque(self, q: np.typing.ArrayLike) -> np.ndarray:
        """Gravity vector g(q) [N·m]."""
        q = as_vector(q, 2, "q")
        m2, lc2 = self.link2_mass, self.link2_com
        c12 = math.cos(q[0] + q[1])
        g1 = (self.m1 * self.lc1 + m2 * self.l1) * self.g * math.cos(q[0]) + m2 * lc2 * self.g * c12
        return np.array([g1, m2 * lc2 * self.g * c12])

    def nonlinear_effects(self, q: np.typing.ArrayLike, v: np.typing.ArrayLike) -> np.ndarray:
        """h(q, q̇) = C(q, q̇)·q̇ + g(q) [N·m]."""
        return self.coriolis_matrix(q, v) @ as_vector(v, 2, "v") + self.gravity_torque(q)

    def forward_dynamics(self, q: np.typing.ArrayLike, v: np.typing.ArrayLike, tau: np.typing.ArrayLike) -> np.ndarray:
        """q̈ = D(q)⁻¹·(τ − h(q, q̇)) [rad/s²]."""
        tau = as_vector(tau, 2, "tau")
        return np.linalg.solve(self.mass_matrix(q), tau - self.nonlinear_effects(q, v))

    def inverse_dynamics(self, q: np.typing.ArrayLike, v: np.typing.ArrayLike, a: np.typing.ArrayLike) -> np.ndarray:
        """τ = D(q)·q̈ + h(q, q̇) [N·m]."""
        return self.mass_matrix(q) @ as_vector(a, 2, "a") + self.nonlinear_effects(q, v)

    # -- URDF -----------------------------------------------------------------------
    def to_yourdfpy(self) -> yourdfpy.URDF:
        """Build the arm as a yourdfpy URDF object (links, joints, inertias, visuals)."""
        blue = yourdfpy.Material(name="blue", color=yourdfpy.Color(rgba=np.array([0.2, 0.4, 0.8, 1.0])))
        orange = yourdfpy.Material(name="orange", color=yourdfpy.Color(rgba=np.array([0.9, 0.5, 0.1, 1.0])))
        grey = yourdfpy.Material(name="grey", color=yourdfpy.Color(rgba=np.array([0.5, 0.5, 0.5, 1.0])))

        def rod(length: float, material: yourdfpy.Material) -> yourdfpy.Visual:
            # URDF cylinders lie along z: pitch by π/2 to lay them along the link's x axis.
            return yourdfpy.Visual(
                origin=_origin(xyz=(length / 2, 0.0, 0.0), rpy=(0.0, math.pi / 2, 0.0)),
                geometry=yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=_LINK_RADIUS, length=length)),
                material=material,
            )

        def inertial(mass: float, com: float, inertia: float) -> yourdfpy.Inertial:
            # Slender link along x: I_yy = I_zz = I (the joint axis is y); I_xx is small
            # but keeps the tensor physical (triangle inequalities hold).
            return yourdfpy.Inertial(
                origin=_origin(xyz=(com, 0.0, 0.0)),
                mass=mass,
                inertia=np.diag([0.01 * inertia, inertia, inertia]),
            )

        joint_visual = yourdfpy.Visual(
            origin=_origin(rpy=(math.pi / 2, 0.0, 0.0)),
            geometry=yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=0.07, length=0.1)),
            material=grey,
        )
        links = [
            yourdfpy.Link(
                name="base_link",
                visuals=[
                    yourdfpy.Visual(
                        origin=_origin(xyz=(0.0, 0.0, -0.05)),
                        geometry=yourdfpy.Geometry(box=yourdfpy.Box(size=np.array([0.2, 0.2, 0.1]))),
                        material=grey,
                    )
                ],
            ),
            yourdfpy.Link(
                name="link1",
                inertial=inertial(self.m1, self.lc1, self.I1),
                visuals=[joint_visual, rod(self.l1, blue)],
            ),
            yourdfpy.Link(
                name="link2",
                inertial=inertial(self.m2, self.lc2, self.I2),
                visuals=[rod(self.l2, orange)],
            ),
            yourdfpy.Link(name="tool"),
        ]
        axis = np.array([0.0, -1.0, 0.0])
        limit = yourdfpy.Limit(
            effort=_EFFORT_LIMIT, velocity=_VELOCITY_LIMIT, lower=-_POSITION_LIMIT, upper=_POSITION_LIMIT
        )
        joints = [
            yourdfpy.Joint(
                name="joint1",
                type="revolute",
                parent="base_link",
                child="link1",
                origin=_origin(),
                axis=axis,
                limit=limit,
            ),
            yourdfpy.Joint(
                name="joint2",
                type="revolute",
                parent="link1",
                child="link2",
                origin=_origin(xyz=(self.l1, 0.0, 0.0)),
                axis=axis,
                limit=limit,
            ),
            yourdfpy.Joint(
                name="tool_joint",
                type="fixed",
                parent="link2",
                child="tool",
                origin=_origin(xyz=(self.l2, 0.0, 0.0)),
            ),
        ]
        if self.payload > 0.0:
            links.append(
                yourdfpy.Link(
                    name="payload",
                    inertial=yourdfpy.Inertial(origin=_origin(), mass=self.payload, inertia=np.zeros((3, 3))),
                    visuals=[
                        yourdfpy.Visual(geometry=yourdfpy.Geometry(sphere=yourdfpy.Sphere(radius=0.06)), material=grey)
                    ],
                )
            )
            joints.append(
                yourdfpy.Joint(
                    name="payload_joint",
                    type="fixed",
                    parent="link2",
                    child="payload",
                    origin=_origin(xyz=(self.l2, 0.0, 0.0)),
                )
            )
        robot = yourdfpy.Robot(name="two_link_arm", links=links, joints=joints, materials=[blue, orange, grey])
        return yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)

    def urdf_string(self) -> str:
        """The URDF XML of this arm, exactly as :meth:`write_urdf` writes it."""
        # yourdfpy's write_xml_string drops its keyword arguments, so serialise here.
        tree = self.to_yourdfpy().write_xml()
        xml = etree.tostring(tree, xml_declaration=True, pretty_print=True, encoding="utf-8")
        return xml.decode("utf-8")

    def write_urdf(self, path: str | Path) -> Path:
        """Write the URDF to ``path`` and return it."""
        path = Path(path)
        path.write_text(self.urdf_string(), encoding="utf-8")
        return path


def _origin(
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0), rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """Homogeneous 4×4 transform from a translation [m] and roll-pitch-yaw [rad]."""
    roll, pitch, yaw = rpy
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rot = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = xyz
    return out
