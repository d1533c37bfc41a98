"""Meshcat views of learning trials: live in a browser, or as one standalone HTML page.

The scene under ``/meshcat/pdtilc``:

- ``robot``: the arm following its trial (its URDF visuals, meshes resolved);
- ``ghost``: a translucent copy on the reference q_d(t) = q(t) − e(t);
- ``paths``: the end-effector path of each trial, one colour per trial, shown while
  that trial plays, and faded (grey) while the next one plays;
- ``labels``: one text panel per trial (case, trial number, mean |e| after Ts),
  visible while that trial plays;
- ``gauge``: a bar whose height is log10 of the current max |e| (1e-7 … 1 rad).

The camera looks at the plane the end effector moves in (the principal plane of its
paths, :func:`frame_view`), and the label and the gauge face the camera.

Every function takes the viewer as an argument (anything with meshcat's
``Visualizer`` interface: ``viewer[path].set_object / set_transform / set_property``
and ``viewer.set_animation``), so tests run with a fake viewer and no server.
:func:`export_html` records the scene with :class:`SceneRecorder`, a stand-in for
meshcat's server, and writes what ``meshcat-server`` would serve, animation included.
"""

from __future__ import annotations

import base64
import io
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import meshcat
import meshcat.animation as mca
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack

from .. import storage
from ..exceptions import ParameterError, ResultFormatError, RobotLoadError
from ..results import ILCResult
from ..robot import Robot, available_robots, load_robot

__all__ = [
    "SceneRecorder",
    "TrialScene",
    "build_animation",
    "export_html",
    "frame_view",
    "load_results",
    "play_trials",
    "robot_for_result",
]

ROOT = "pdtilc"
GAUGE_DECADES = (-7.0, 0.0)  # log10 |e| shown by the gauge, bottom to top [rad]
_CYLINDER_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])  # three.js y → z


@dataclass(frozen=True)
class GeometryItem:
    """One visual geometry, fixed to a joint frame."""

    name: str
    joint: int
    local: np.ndarray  # joint frame → geometry frame (with mesh scale and the cylinder axis fix)
    geometry: Any
    color: tuple[float, float, float, float]


def _mesh_geometry(path: str) -> Any:
    suffix = Path(path).suffix.lower()
    loaders = {".dae": mg.DaeMeshGeometry, ".stl": mg.StlMeshGeometry, ".obj": mg.ObjMeshGeometry}
    return loaders[suffix].from_file(path) if suffix in loaders else None


def robot_geometry(robot: Robot, kind: str = "visual") -> list[GeometryItem]:
    """Meshcat geometries of the robot's URDF ``visual`` or ``collision`` elements."""
    gtype = pin.GeometryType.VISUAL if kind == "visual" else pin.GeometryType.COLLISION
    try:
        model = pin.buildGeomFromUrdfString(
            robot.model, robot.urdf_xml, gtype, package_dirs=[str(d) for d in robot.package_dirs]
        )
    except (RuntimeError, ValueError) as err:
        raise RobotLoadError(f"cannot build the {kind} geometry of {robot.name!r}: {err}") from err
    items = []
    for obj in model.geometryObjects:
        geom = obj.geometry
        local = np.array(obj.placement.homogeneous)
        shape = None
        if obj.meshPath and Path(obj.meshPath).suffix.lower() in (".dae", ".stl", ".obj"):
            shape = _mesh_geometry(obj.meshPath)
            local = local @ np.diag([*np.asarray(obj.meshScale, dtype=float), 1.0])
        elif type(geom).__name__ == "Box":
            shape = mg.Box(list(2.0 * np.asarray(geom.halfSide, dtype=float)))
        elif type(geom).__name__ == "Cylinder":
            shape = mg.Cylinder(2.0 * geom.halfLength, geom.radius)
            local = local @ _CYLINDER_TO_Z
        elif type(geom).__name__ == "Sphere":
            shape = mg.Sphere(geom.radius)
        if shape is None:
            continue
        color = tuple(float(c) for c in obj.meshColor)
        items.append(GeometryItem(obj.name, int(obj.parentJoint), local, shape, color))  # type: ignore[arg-type]
    return items


def _rgb_int(rgb: Sequence[float]) -> int:
    r, g, b = (int(round(255 * max(0.0, min(1.0, c)))) for c in rgb[:3])
    return r * 256**2 + g * 256 + b


def _text_png(lines: Sequence[str], width: int = 1024, height: int = 128) -> bytes:
    """Dark text on a light panel, the font sized so that the longest line fits."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.new("L", (width, height), 248)  # grayscale: a quarter of RGBA's bytes
    draw = ImageDraw.Draw(image)

    def font_of(size: int) -> Any:
        try:
            return ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1 has no scalable default font
            return ImageFont.load_default()

    size = int(height / (1.15 * len(lines) + 0.3))
    # Text length grows about linearly with the font size: one measure, then a check.
    longest = max(draw.textlength(line, font=font_of(size)) for line in lines)
    if longest > width - 24:
        size = max(8, int(size * (width - 24) / longest))
    while size > 8 and max(draw.textlength(line, font=font_of(size)) for line in lines) > width - 24:
        size -= 1
    font = font_of(size)
    top = (height - 1.15 * size * len(lines)) / 2
    for i, line in enumerate(lines):
        draw.text((12, top + i * size * 1.15), line, fill=20, font=font)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def _text_panel(lines: Sequence[str], width_m: float, aspect: int = 8) -> tuple[mg.Box, mg.Material]:
    """A thin box [width_m × width_m/aspect] in its x–z plane, the text on its −y face."""
    png = _text_png(lines, width=128 * aspect, height=128)
    texture = mg.ImageTexture(image=mg.PngImage(png))
    # Opaque: a transparent panel shows its mirrored back face through the front.
    material = mg.MeshBasicMaterial(map=texture)
    return mg.Box([width_m, 0.001 * width_m, width_m / aspect]), material


FIELD_OF_VIEW_DEG = 75.0  # meshcat's perspective camera (vertical)
ASPECT = 1.4  # width / height assumed of the browser pane when framing
GAUGE_LEFT_U = 5.2  # room left of the motion for the gauge and its captions [text units]
LABEL_TOP_U = 4.0  # room above the motion for the gauge caption and the label [text units]
LABEL_WIDTH_U = 12.0  # width of the trial label [text units]; its height is 1/8 of that


@dataclass(frozen=True)
class View:
    """Where the camera looks from, and the layout of label and gauge in the image plane.

    ``right``, ``up`` and ``toward`` (from the target to the camera) are orthonormal, world
    frame; lengths are in metres in the plane through ``target`` facing the camera.
    """

    target: np.ndarray
    right: np.ndarray
    up: np.ndarray
    toward: np.ndarray
    distance: float
    content: tuple[float, float, float, float]  # (left, right, bottom, top) of the arm's motion
    unit: float  # [m] the size of text panels

    def rotation(self) -> np.ndarray:
        """A frame with x = right, −y = toward the camera, z = up (panels face the camera)."""
        return np.column_stack([self.right, -self.toward, self.up])

    def pose(self, across: float, upward: float) -> np.ndarray:
        """Homogeneous pose of a camera-facing item at (across, upward) [m] from the target."""
        out = np.eye(4)
        out[:3, :3] = self.rotation()
        out[:3, 3] = self.target + across * self.right + upward * self.up
        return out


def frame_view(points: np.ndarray, *, fov_deg: float = FIELD_OF_VIEW_DEG, aspect: float = ASPECT) -> View:
    """A camera that frames ``points`` (3 × N, world [m]) from the normal of their principal plane.

    The normal is the direction of least spread of the points (PCA); the camera looks along it,
    from the side of −y for a plane that contains z (the paper's arm moves in x–z), a little from
    above, and from above at 55° elevation when the motion is nearly horizontal. The view leaves
    room for the gauge on the left and the label on top.
    """
    pts = np.asarray(points, dtype=float).reshape(3, -1)
    centre = pts.mean(axis=1)
    spread, axes = np.linalg.eigh(np.cov(pts - centre[:, None]) if pts.shape[1] > 1 else np.zeros((3, 3)))
    normal = axes[:, 0] if spread[-1] > 1e-12 else np.array([0.0, -1.0, 0.0])
    z = np.array([0.0, 0.0, 1.0])
    if abs(normal[2]) > 0.8:  # moving in a horizontal plane: an oblique view from above
        flat = np.array([0.0, -1.0, 0.0])
        toward = np.cos(np.radians(55.0)) * flat + np.sin(np.radians(55.0)) * z
    else:
        normal = normal - normal[2] * z  # look horizontally at a vertical-ish plane ...
        normal /= np.linalg.norm(normal)
        if normal @ np.array([0.0, -1.0, 0.0]) < -1e-9 or (
            abs(normal[1]) <= 1e-9 and normal[0] < 0
        ):  # ... from the −y side
            normal = -normal
        toward = normal + 0.2 * z  # ... and a little from above
    toward = toward / np.linalg.norm(toward)
    up = z - (z @ toward) * toward
    up /= np.linalg.norm(up)
    right = np.cross(up, toward)
    across, upward = right @ (pts - centre[:, None]), up @ (pts - centre[:, None])
    left, rightmost, bottom, top = across.min(), across.max(), upward.min(), upward.max()
    size = max(rightmost - left, top - bottom, 0.2)
    unit = 0.07 * size
    # The gauge and its captions take the left, the label the top (see TrialScene.place, _draw_static).
    right_edge = max(rightmost, left - GAUGE_LEFT_U * unit + (LABEL_WIDTH_U + 1.0) * unit)
    box = (left - GAUGE_LEFT_U * unit, right_edge, bottom - 0.5 * unit, top + LABEL_TOP_U * unit)
    half_w, half_h = 0.5 * (box[1] - box[0]), 0.5 * (box[3] - box[2])
    mid_x, mid_y = 0.5 * (box[0] + box[1]), 0.5 * (box[2] + box[3])
    target = centre + mid_x * right + mid_y * up
    # Far enough that the box (in the target's plane) and every point (nearer or farther) are in the frustum.
    tan_v = math.tan(math.radians(fov_deg) / 2.0)
    rel = pts - target[:, None]
    depth = toward @ rel
    needed = [half_h / tan_v, half_w / (aspect * tan_v)]
    needed += [
        float(np.max(depth + np.abs(up @ rel) / tan_v)),
        float(np.max(depth + np.abs(right @ rel) / (aspect * tan_v))),
    ]
    distance = 1.08 * max(needed)
    content = (float(left - mid_x), float(rightmost - mid_x), float(bottom - mid_y), float(top - mid_y))
    return View(target, right, up, toward, float(distance), content, float(unit))


class TrialScene:
    """The robot, its ghost, the gauge and the camera, loaded into a viewer.

    Joint frames are nodes ``<root>/robot/j<i>`` (and ``<root>/ghost/j<i>``) whose
    transforms are the joint placements oMi from Pinocchio's forward kinematics; each
    geometry is a child with its fixed local placement.
    """

    def __init__(self, robot: Robot, viewer: Any, *, root: str = ROOT, ghost_kind: str = "collision") -> None:
        self.robot = robot
        self.viewer = viewer
        self.root = root
        self.data = robot.model.createData()
        self.items = robot_geometry(robot, "visual")
        ghost = robot_geometry(robot, ghost_kind) if ghost_kind != "visual" else self.items
        self.ghost_items = ghost or self.items
        self.reach = self._reach()

    def _reach(self) -> float:
        """A length scale of the arm [m]: the distance from the base to the farthest joint at neutral."""
        pin.forwardKinematics(self.robot.model, self.data, self.robot.neutral())
        far = max((np.linalg.norm(self.data.oMi[i].translation) for i in range(self.robot.model.njoints)), default=1.0)
        tip = np.linalg.norm(self.robot.frame_placement(self.robot.neutral(), self.robot.end_effector_frame())[:3, 3])
        return float(max(far, tip, 0.3))

    def node(self, group: str, joint: int) -> str:
        """Viewer path of a joint frame node."""
        return f"{self.root}/{group}/j{joint}"

    def load(self) -> None:
        """Send every object once: robot, ghost, gauge, camera and background."""
        for group, items, ghost in (("robot", self.items, False), ("ghost", self.ghost_items, True)):
            for k, item in enumerate(items):
                path = f"{self.node(group, item.joint)}/{k}_{item.name}"
                if ghost:
                    material = mg.MeshPhongMaterial(color=0x6FA8DC, transparent=True, opacity=0.3)
                else:
                    material = mg.MeshPhongMaterial(color=_rgb_int(item.color))
                self.viewer[path].set_object(item.geometry, material)
                self.viewer[path].set_transform(item.local)
        r = self.reach
        gauge = self.viewer[f"{self.root}/gauge"]
        gauge.set_transform(_translation([-1.1 * r, 0.0, -0.2 * r]))
        gauge["frame"].set_object(
            mg.Box([0.04 * r, 0.04 * r, r]), mg.MeshBasicMaterial(color=0xCCCCCC, opacity=0.35, transparent=True)
        )
        gauge["frame"].set_transform(_translation([0.0, 0.0, 0.5 * r]))
        bar = gauge["bar"]
        bar["shape"].set_object(mg.Box([0.03 * r, 0.03 * r, r]), mg.MeshBasicMaterial(color=0xD62728))
        bar["shape"].set_transform(_translation([0.0, 0.0, 0.5 * r]))
        lo, hi = GAUGE_DECADES
        panel, material = _text_panel(["max |e|", "log scale"], 0.3 * r, aspect=2)
        gauge["legend"].set_object(panel, material)
        gauge["legend"].set_transform(_translation([0.0, 0.0, 1.12 * r]))
        for name, text, height in (("top", f"{10**hi:g} rad", 1.0), ("bottom", f"1e{lo:.0f} rad", 0.0)):
            panel, material = _text_panel([text], 0.24 * r, aspect=4)
            gauge[f"tick_{name}"].set_object(panel, material)
            gauge[f"tick_{name}"].set_transform(_translation([-0.16 * r, 0.0, height * r]))
        self.viewer["/Background"].set_property("top_color", [0.95, 0.95, 0.97])
        self.viewer["/Background"].set_property("bottom_color", [0.75, 0.78, 0.82])
        # Look at the arm from −y (the paper's arm moves in the x–z plane); meshcat's camera
        # position is given in its y-up frame: (x, z, −y).
        self.viewer["/Cameras/default"].set_transform(_translation([0.3 * r, 0.0, 0.3 * r]))
        self.viewer["/Cameras/default/rotated/<object>"].set_property("position", [0.5 * r, 0.6 * r, 2.1 * r])

    def place(self, view: View) -> None:
        """Point the camera as ``view`` says; the gauge left of the motion, as tall as it, facing the camera."""
        left, _, bottom, top = view.content
        u = view.unit
        height = max(top - bottom, 4.0 * u)
        gauge = self.viewer[f"{self.root}/gauge"]
        gauge.set_transform(view.pose(left - 1.5 * u, bottom))
        gauge["frame"].set_object(
            mg.Box([0.5 * u, 0.5 * u, height]), mg.MeshBasicMaterial(color=0xCCCCCC, opacity=0.35, transparent=True)
        )
        gauge["frame"].set_transform(_translation([0.0, 0.0, 0.5 * height]))
        gauge["bar"]["shape"].set_object(mg.Box([0.4 * u, 0.4 * u, height]), mg.MeshBasicMaterial(color=0xD62728))
        gauge["bar"]["shape"].set_transform(_translation([0.0, 0.0, 0.5 * height]))
        lo, hi = GAUGE_DECADES
        for name, text, z in (("top", f"{10**hi:g} rad", height), ("bottom", f"1e{lo:.0f} rad", 0.0)):
            panel, material = _text_panel([text], 3.0 * u, aspect=4)
            gauge[f"tick_{name}"].set_object(panel, material)
            gauge[f"tick_{name}"].set_transform(_translation([-2.0 * u, 0.0, z]))
        panel, material = _text_panel(["max |e|", "log scale"], 3.0 * u, aspect=2)
        gauge["legend"].set_object(panel, material)
        gauge["legend"].set_transform(_translation([-1.0 * u, 0.0, height + 1.4 * u]))
        # meshcat's orbit controls look at the world origin whatever the camera's parent frame: move the
        # scene so that the view's target sits there, and put the camera along the view's normal.
        self.viewer[self.root].set_transform(_translation([float(x) for x in -view.target]))
        for helper in ("/Grid", "/Axes"):  # the ground grid and world axes would cut through the moved scene
            self.viewer[helper].set_property("visible", False)
        offset = view.toward * view.distance
        self.viewer["/Cameras/default"].set_transform(np.eye(4))
        # meshcat's camera position is given in its y-up frame: (x, z, −y).
        self.viewer["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])]
        )

    def joint_transforms(self, q: np.ndarray) -> list[np.ndarray]:
        """OMi for every joint i (0 = universe) at configuration q, from Pinocchio's FK."""
        pin.forwardKinematics(self.robot.model, self.data, np.asarray(q, dtype=float))
        return [np.array(self.data.oMi[i].homogeneous) for i in range(self.robot.model.njoints)]

    def joints_with_geometry(self, group: str) -> list[int]:
        """Joints that carry at least one geometry of ``group``."""
        items = self.items if group == "robot" else self.ghost_items
        return sorted({item.joint for item in items})

    def show(self, q: np.ndarray, q_ref: np.ndarray | None = None) -> None:
        """Place the robot at q and the ghost at q_ref."""
        for group, config in (("robot", q), ("ghost", q_ref)):
            if config is None:
                continue
            transforms = self.joint_transforms(config)
            for j in self.joints_with_geometry(group):
                self.viewer[self.node(group, j)].set_transform(transforms[j])

    def set_gauge(self, max_error: float) -> None:
        """Set the gauge bar to log10 of max |e|."""
        self.viewer[f"{self.root}/gauge/bar"].set_transform(np.diag([1.0, 1.0, gauge_fraction(max_error), 1.0]))

    def end_effector_path(self, q: np.ndarray) -> np.ndarray:
        """3 × N end-effector positions [m] along the configurations q (N × n)."""
        fid = self.robot.frame_id(self.robot.end_effector_frame())
        out = np.empty((3, len(q)))
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(self.robot.model, self.data, qi)
            out[:, i] = self.data.oMf[fid].translation
        return out


def gauge_fraction(max_error: float) -> float:
    """Height of the gauge bar in [0.01, 1] for an error [rad] (log scale over GAUGE_DECADES)."""
    lo, hi = GAUGE_DECADES
    value = (math.log10(max(max_error, 1e-300)) - lo) / (hi - lo)
    return float(min(1.0, max(0.01, value)))


def _translation(xyz: Sequence[float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = xyz
    return out


def _trial_color(k: int, total: int) -> int:
    import matplotlib

    # viridis up to 0.8: its last, light yellow hardly shows on the light background
    rgba = matplotlib.colormaps["viridis"](0.0 if total <= 1 else 0.8 * k / (total - 1))
    return _rgb_int(rgba)


@dataclass(frozen=True)
class Segment:
    """One trial on the animation timeline."""

    label: str
    run: str
    trial: int
    result: ILCResult
    samples: np.ndarray  # sample indices shown, one per animation frame


def timeline(results: Mapping[str, ILCResult], trials: Sequence[int] | None, fps: float, speed: float) -> list[Segment]:
    """The trials to play, in order, with the samples shown at ``fps`` frames per second of play."""
    if not fps > 0 or not speed > 0:
        raise ParameterError(f"fps and speed must be > 0, got fps={fps!r}, speed={speed!r}")
    segments = []
    for run, result in results.items():
        if len(result) == 0:
            continue
        chosen = list(range(1, len(result) + 1)) if trials is None else list(trials)
        for k in chosen:
            if not 1 <= k <= len(result):
                raise ParameterError(f"trial {k} does not exist in {run!r}: it has trials 1..{len(result)}")
            t = result.trials[k - 1].t
            dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
            step = max(1, int(round(speed / (fps * dt))))
            samples = np.arange(0, len(t), step)
            if samples[-1] != len(t) - 1:
                samples = np.append(samples, len(t) - 1)
            prefix = f"{run} · " if len(results) > 1 else ""
            mae = max(result.metrics[k - 1].mae_after_ts)
            segments.append(
                Segment(f"{prefix}trial {k}/{len(result)} · mean |e| after Ts {mae:.1e} rad", run, k, result, samples)
            )
    if not segments:
        raise ParameterError("nothing to play: the results hold no trial")
    return segments


def _paths(scene: TrialScene, segments: Sequence[Segment]) -> list[np.ndarray]:
    """The end-effector path (3 × N [m]) of each segment, at its animation samples."""
    return [scene.end_effector_path(seg.result.trials[seg.trial - 1].q[seg.samples]) for seg in segments]


def scene_view(scene: TrialScene, segments: Sequence[Segment], paths: Sequence[np.ndarray]) -> View:
    """The view that frames the end-effector paths and the arm along the played trials."""
    joints = []
    for seg in segments:
        q = seg.result.trials[seg.trial - 1].q[seg.samples]
        for qi in q[:: max(1, len(q) // 40)]:
            joints += [m[:3, 3] for m in scene.joint_transforms(qi)]
    return frame_view(np.hstack([*paths, np.array(joints).T]))


def _draw_static(
    scene: TrialScene, segments: Sequence[Segment], paths: Sequence[np.ndarray], view: View, *, animated: bool = False
) -> None:
    """End-effector paths (one colour per trial, current and faded previous) and the per-trial labels.

    Live, their visibility is switched per segment (:func:`_show_segment`); ``animated``, all are visible
    and the animation scales the hidden ones away (:func:`build_animation`).
    """
    for idx, (seg, pts) in enumerate(zip(segments, paths)):
        color = _trial_color(idx, len(segments))
        current = scene.viewer[f"{scene.root}/paths/{idx}/current"]
        current.set_object(mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=color, linewidth=2)))
        current.set_property("visible", animated or idx == 0)
        faded = mg.LineBasicMaterial(color=0x777777, linewidth=1, transparent=True, opacity=0.45)
        previous = scene.viewer[f"{scene.root}/paths/{idx}/previous"]
        previous.set_object(mg.Line(mg.PointsGeometry(pts), faded))
        previous.set_property("visible", animated)
        panel, text = _text_panel([seg.label], LABEL_WIDTH_U * view.unit)
        label = scene.viewer[f"{scene.root}/labels/{idx}"]
        label.set_object(panel, text)
        # Centred in the view (the target is the middle of the framed box), above the gauge caption.
        label.set_transform(view.pose(0.0, view.content[3] + (LABEL_TOP_U - 0.9) * view.unit))
        label.set_property("visible", animated or idx == 0)


def _show_segment(scene: TrialScene, count: int, idx: int) -> None:
    """Live viewer: the label and path of segment idx, the previous path faded, nothing else."""
    for other in range(count):
        scene.viewer[f"{scene.root}/labels/{other}"].set_property("visible", other == idx)
        scene.viewer[f"{scene.root}/paths/{other}/current"].set_property("visible", other == idx)
        scene.viewer[f"{scene.root}/paths/{other}/previous"].set_property("visible", other == idx - 1)


def _clip(frames: list[int], tracks: dict[str, tuple[str, list[Any]]], fps: float) -> mca.AnimationClip:
    return mca.AnimationClip(
        tracks={
            name: mca.AnimationTrack(name, jstype, list(frames), values) for name, (jstype, values) in tracks.items()
        },
        fps=fps,
    )


def build_animation(scene: TrialScene, segments: Sequence[Segment], fps: float) -> mca.Animation:
    """A meshcat animation of every segment in turn: robot, ghost, label visibility, gauge."""
    animation = mca.Animation(default_framerate=fps)
    frames: list[int] = []
    poses: dict[str, list[np.ndarray]] = {}
    gauge: list[list[float]] = []
    frame = 0
    starts = []
    for seg in segments:
        trial = seg.result.trials[seg.trial - 1]
        starts.append(frame)
        for i in seg.samples:
            for group, config in (("robot", trial.q[i]), ("ghost", trial.q[i] - trial.e[i])):
                transforms = scene.joint_transforms(config)
                for j in scene.joints_with_geometry(group):
                    poses.setdefault(scene.node(group, j), []).append(transforms[j])
            gauge.append([1.0, 1.0, gauge_fraction(float(np.max(np.abs(trial.e[i]))))])
            frames.append(frame)
            frame += 1
    for path, mats in poses.items():
        animation.clips[_path_of(scene.viewer, path)] = _clip(
            frames,
            {
                "position": ("vector3", [list(m[:3, 3]) for m in mats]),
                "quaternion": ("quaternion", [_js_quaternion(m) for m in mats]),
            },
            fps,
        )
    animation.clips[_path_of(scene.viewer, f"{scene.root}/gauge/bar")] = _clip(
        frames, {"scale": ("vector3", gauge)}, fps
    )
    # Segment idx is shown over [start_idx, start_idx+1); the last one stays shown once the animation has ended.
    bounds: list[int | None] = [*starts, None]
    count = len(starts)
    for idx in range(count):
        shown = {
            f"labels/{idx}": (bounds[idx], bounds[idx + 1]),
            f"paths/{idx}/current": (bounds[idx], bounds[idx + 1]),
            f"paths/{idx}/previous": (bounds[idx + 1], bounds[idx + 2]) if idx + 1 < count else (None, None),
        }
        for node, (start, end) in shown.items():
            keys, values = _step_keys(start, end, frame)
            animation.clips[_path_of(scene.viewer, f"{scene.root}/{node}")] = _clip(
                keys, {"scale": ("vector3", [[v, v, v] for v in values])}, fps
            )
    return animation


HIDDEN_SCALE = 1e-6
"""Scale of a node while it is hidden in the animation. Visibility is animated through the scale: meshcat
stops and resets its clips once they have all ended, and a boolean ``visible`` track then loses its last
value (the last trial's label vanished at the end), while scales, like the poses, keep theirs."""


def _step_keys(start: int | None, end: int | None, frames: int) -> tuple[list[int], list[float]]:
    """Keyframes of a scale that is 1 on frames [start, end) (end None: to the last frame) and tiny elsewhere."""

    def scale(k: int) -> float:
        return 1.0 if start is not None and start <= k and (end is None or k < end) else HIDDEN_SCALE

    edges = {0, frames - 1}
    for k in (start, end):
        if k is not None:
            edges |= {k - 1, k}
    keys = sorted(k for k in edges if 0 <= k < frames)
    return keys, [scale(k) for k in keys]


def _js_quaternion(matrix: np.ndarray) -> list[float]:
    """three.js order (x, y, z, w) of a homogeneous transform's rotation (Pinocchio's, faster than meshcat's)."""
    q = pin.Quaternion(np.ascontiguousarray(matrix[:3, :3]))
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


def _path_of(viewer: Any, path: str) -> Any:
    node = viewer[path]
    return getattr(node, "path", path)


def play_trials(
    scene: TrialScene,
    segments: Sequence[Segment],
    *,
    fps: float,
    sleep: Callable[[float], None] = time.sleep,
    on_frame: Callable[[Segment, float, float], None] | None = None,
) -> int:
    """Stream the segments frame by frame to a live viewer; returns the number of frames sent."""
    sent = 0
    for idx, seg in enumerate(segments):
        _show_segment(scene, len(segments), idx)
        trial = seg.result.trials[seg.trial - 1]
        for i in seg.samples:
            start = time.perf_counter()
            scene.show(trial.q[i], trial.q[i] - trial.e[i])
            err = float(np.max(np.abs(trial.e[i])))
            scene.set_gauge(err)
            if on_frame is not None:
                on_frame(seg, float(trial.t[i]), err)
            sent += 1
            sleep(max(0.0, 1.0 / fps - (time.perf_counter() - start)))
    return sent


def _compact_animation(data: dict[str, Any]) -> dict[str, Any]:
    """The same animation with each track's keys as two float32 arrays (times, values).

    three.js' ``AnimationClip.parse`` reads ``times`` and ``values`` when a track has no
    ``keys``; meshcat's msgpack decoder turns extension 0x17 into a ``Float32Array``. This
    drops the per-key ``{"time": …, "value": …}`` maps and halves every number.
    """
    out = dict(data)
    animations = []
    for item in data["animations"]:
        clip = dict(item["clip"])
        tracks = []
        for track in clip["tracks"]:
            keys = track["keys"]
            if track["type"] in ("vector3", "quaternion", "number") and keys:
                times = np.array([k["time"] for k in keys], dtype=np.float32)
                values = np.array([k["value"] for k in keys], dtype=np.float32).ravel()
                track = {
                    "name": track["name"],
                    "type": track["type"],
                    "times": umsgpack.Ext(0x17, times.tobytes()),
                    "values": umsgpack.Ext(0x17, values.tobytes()),
                }
            tracks.append(track)
        clip["tracks"] = tracks
        animations.append({**item, "clip": clip})
    out["animations"] = animations
    return out


class SceneRecorder:
    """A stand-in for meshcat's server window: keeps the scene tree, writes it as one HTML page.

    Pass it as ``meshcat.Visualizer(window=SceneRecorder())``; the HTML is what
    ``meshcat-server`` returns for ``get_scene``, so it opens offline with the viewer's
    own controls (the animation's play, pause and time slider included).
    """

    def __init__(self) -> None:
        self.nodes: dict[str, dict[str, Any]] = {}
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        """Record one meshcat command (same lowering as the ZMQ window)."""
        data = command.lower()
        self.commands.append(data)
        kind, path = data["type"], data["path"]
        # The animation is packed once, compacted: packing meshcat's per-key maps took most of the export time.
        packed = umsgpack.packb(_compact_animation(data) if kind == "set_animation" else data)
        if kind == "delete":
            for key in [k for k in self.nodes if k == path or k.startswith(path + "/")]:
                del self.nodes[key]
            return
        node = self.nodes.setdefault(path, {"object": None, "transform": None, "properties": [], "animation": None})
        if kind == "set_object":
            node["object"], node["properties"] = packed, []
        elif kind == "set_transform":
            node["transform"] = packed
        elif kind == "set_property":
            node["properties"].append(packed)
        elif kind == "set_animation":
            node["animation"] = packed

    def static_html(self, title: str = "pdtilc trials") -> str:
        """The recorded scene as a standalone HTML page (viewer JavaScript inlined)."""
        js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
        blobs = []
        for path in sorted(self.nodes, key=lambda p: (p.count("/"), p)):
            node = self.nodes[path]
            for key in ("object", "properties", "transform", "animation"):
                value = node[key]
                for blob in value if isinstance(value, list) else [value]:
                    if blob is not None:
                        blobs.append(base64.b64encode(blob).decode("ascii"))
        commands = ",\n".join(f'"{b}"' for b in blobs)
        return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = [
{commands}
];
for (const c of commands) {{
  const bytes = Uint8Array.from(atob(c), ch => ch.charCodeAt(0));
  viewer.handle_command_bytearray(bytes);
}}
</script>
</body>
</html>
"""

    def get_scene(self) -> str:
        """Same as :meth:`static_html` (meshcat's name for it)."""
        return self.static_html()


def robot_for_result(result: ILCResult) -> Robot:
    """Reload the robot a saved result was computed on (its URDF file, or its name)."""
    meta = result.meta
    locked = meta.get("locked_joints") or {}
    path = meta.get("urdf_path")
    name = meta.get("robot")
    # A named robot reloads by name (its package:// meshes resolve); otherwise by its file.
    source = name if name in available_robots() else (path if path and Path(path).is_file() else name)
    if not source:
        raise ResultFormatError("the saved result does not say which robot it ran on (meta.robot)")
    robot = load_robot(source, locked_joints=locked)
    if robot.joint_names != meta.get("joint_names", robot.joint_names):
        raise ResultFormatError(
            f"robot {source!r} now has joints {robot.joint_names}; the result was computed "
            f"with {meta.get('joint_names')}"
        )
    return robot


def load_results(folder: str | Path) -> dict[str, ILCResult]:
    """Saved results in a folder: the folder itself, or any folder below it.

    ``pdtilc paper`` writes ``case1/``, ``case2/``; ``pdtilc run`` writes ``<dir>/run/``, so
    ``results/`` holds ``results/run/<config>/run/``: every folder with a ``metrics.json`` below
    ``folder`` is found. Runs saved after a divergence (``*_partial``) are shown only when
    nothing else is there. All runs must be of one robot (one scene shows one arm).
    """
    folder = Path(folder)
    if (folder / "metrics.json").is_file():
        return {folder.name: ILCResult.load(folder)}
    from .rundir import manifest_results

    # A pdtilc output folder: the results of its current set, wherever a publication left them.
    current = manifest_results(folder) or {}
    located = {name: path for name, path in current.items() if (path / "metrics.json").is_file()}
    if not located:  # anything else: every saved result below, never a hidden (staging, trash, .old) copy
        subs = sorted(m.parent for m in folder.rglob("metrics.json")) if folder.is_dir() else []
        subs = [s for s in subs if not any(part.startswith(".") for part in s.relative_to(folder).parts)]
        if not subs:
            raise ResultFormatError(
                f"no saved result in {str(folder)!r}: expected metrics.json there or in a folder below"
            )
        complete = [
            s for s in subs if not s.name.endswith("_partial") and "checkpoint" not in s.relative_to(folder).parts
        ]
        located = {sub.relative_to(folder).as_posix(): sub for sub in complete or subs}
    found = {_pretty(name): ILCResult.load(path) for name, path in located.items()}
    robots: dict[str, list[str]] = {}
    for name, result in found.items():
        robots.setdefault(str(result.meta.get("robot")), []).append(name)
    if len(robots) > 1:
        listing = "; ".join(f"{robot}: {', '.join(names)}" for robot, names in robots.items())
        raise ResultFormatError(
            f"{str(folder)!r} holds runs of {len(robots)} robots ({listing}); "
            "one scene shows one arm: give one of those folders"
        )
    return found


def _pretty(name: str) -> str:
    return f"Case {name[4:]}" if name.startswith("case") and name[4:].isdigit() else name


HTML_FPS = 20.0
"""Frames per second of playback of every HTML page (``pdtilc paper/run --html`` and ``pdtilc view --html``)."""
HTML_SPEED = 2.0
"""Simulated seconds per second of playback of every HTML page."""


def export_html(
    results: Mapping[str, ILCResult] | ILCResult,
    path: str | Path,
    *,
    robot: Robot | None = None,
    trials: Sequence[int] | None = None,
    fps: float = HTML_FPS,
    speed: float = HTML_SPEED,
) -> Path:
    """Write one standalone HTML page that plays the trials (play, pause and time slider).

    The page opens paused on the first frame: *Open Controls → Animations → play* starts it.

    Args:
        trials: 1-based trials to include (default: all).
        fps: animation frames per second of playback.
        speed: simulated seconds per second of playback.

    """
    runs = {"run": results} if isinstance(results, ILCResult) else dict(results)
    first = next(iter(runs.values()))
    robot = robot or robot_for_result(first)
    recorder = SceneRecorder()
    viewer = meshcat.Visualizer(window=recorder)
    scene = TrialScene(robot, viewer)
    segments = timeline(runs, trials, fps, speed)
    paths = _paths(scene, segments)
    view = scene_view(scene, segments, paths)
    scene.load()
    scene.place(view)
    _draw_static(scene, segments, paths, view, animated=True)
    first_trial = segments[0].result.trials[segments[0].trial - 1]
    scene.show(first_trial.q[0], first_trial.q[0] - first_trial.e[0])
    viewer.set_animation(build_animation(scene, segments, fps), play=False, repetitions=1)
    return storage.atomic_write(path, recorder.static_html(f"pdtilc: {robot.name}"))


def view_live(
    results: Mapping[str, ILCResult],
    *,
    trials: Sequence[int] | None = None,
    speed: float = 1.0,
    fps: float = 30.0,
    viewer: Any = None,
    print_fn: Callable[[str], None] = print,
) -> int:
    """Start (or use) a Meshcat server and stream the trials; returns the frames sent."""
    first = next(iter(results.values()))
    robot = robot_for_result(first)
    if viewer is None:
        viewer = meshcat.Visualizer()
        print_fn(f"Meshcat is serving the trials at {viewer.url()}")
    scene = TrialScene(robot, viewer)
    segments = timeline(results, trials, fps, speed)
    paths = _paths(scene, segments)
    view = scene_view(scene, segments, paths)
    scene.load()
    scene.place(view)
    _draw_static(scene, segments, paths, view)

    def report(seg: Segment, t: float, err: float) -> None:
        print_fn(f"\r{seg.label}  t = {t:6.2f} s  max |e| = {err:.2e} rad")

    return play_trials(scene, segments, fps=fps, on_frame=report)
