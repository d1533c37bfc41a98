"""Meshcat views with an injected fake viewer (no server), the HTML export, and a live smoke test."""

from __future__ import annotations

import base64
import re

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

import pdtilc_pin as p
from pdtilc_pin.app.visualize import (
    FIELD_OF_VIEW_DEG,
    TrialScene,
    build_animation,
    export_html,
    frame_view,
    gauge_fraction,
    load_results,
    play_trials,
    robot_for_result,
    timeline,
)


class FakeNode:
    def __init__(self, viewer: FakeViewer, path: str) -> None:
        self.viewer, self.path = viewer, path

    def __getitem__(self, sub: str) -> FakeNode:
        return self.viewer[f"{self.path}/{sub}"]

    def set_object(self, geometry, material=None):
        self.viewer.objects[self.path] = (geometry, material)

    def set_transform(self, matrix):
        self.viewer.transforms.setdefault(self.path, []).append(np.array(matrix))

    def set_property(self, key, value):
        self.viewer.properties.setdefault(self.path, []).append((key, value))

    def delete(self):
        self.viewer.objects.pop(self.path, None)


class FakeViewer:
    """The part of meshcat.Visualizer the scene uses, recording every call."""

    def __init__(self) -> None:
        self.objects: dict[str, object] = {}
        self.transforms: dict[str, list[np.ndarray]] = {}
        self.properties: dict[str, list[tuple[str, object]]] = {}
        self.animations: list[object] = []

    def __getitem__(self, path: str) -> FakeNode:
        return FakeNode(self, path.strip("/"))

    def set_animation(self, animation, play=True, repetitions=1):
        self.animations.append(animation)


def _fk(robot: p.Robot, q: np.ndarray) -> list[np.ndarray]:
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return [np.array(data.oMi[i].homogeneous) for i in range(robot.model.njoints)]


@pytest.fixture(scope="module")
def short_run() -> p.ILCResult:
    robot = p.load_robot("two_link")
    return p.run_ilc(
        robot,
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.5),
        p.PDTypeILC.paper(),
        trials=3,
        duration=1.0,
        seed=0,
    )


@pytest.mark.parametrize("name", ["two_link", "ur5", "panda"])
def test_transforms_sent_equal_forward_kinematics(name):
    robot = p.load_robot(name)
    viewer = FakeViewer()
    scene = TrialScene(robot, viewer)
    scene.load()
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-1, 1, robot.nv), rng.uniform(-1, 1, robot.nv)
    scene.show(q, qd)
    fk_q, fk_qd = _fk(robot, q), _fk(robot, qd)
    moved = scene.joints_with_geometry("robot")
    assert len(moved) >= robot.nv  # every moving link carries geometry
    for j in moved:
        np.testing.assert_allclose(viewer.transforms[f"pdtilc/robot/j{j}"][-1], fk_q[j], atol=1e-12)
    for j in scene.joints_with_geometry("ghost"):
        np.testing.assert_allclose(viewer.transforms[f"pdtilc/ghost/j{j}"][-1], fk_qd[j], atol=1e-12)
    # The robot shows its own geometry: every visual of the URDF became an object.
    assert sum(path.startswith("pdtilc/robot/") for path in viewer.objects) == len(scene.items) > 0


def test_two_link_shows_its_own_geometry():
    scene = TrialScene(p.load_robot("two_link"), FakeViewer())
    kinds = sorted(type(item.geometry).__name__ for item in scene.items)
    assert kinds == ["Box", "Cylinder", "Cylinder", "Cylinder"]
    # The cylinder of link 1 lies along the link (x), 1 m long, centred at 0.5 m.
    rod = [i for i in scene.items if i.joint == 1 and abs(i.geometry.height - 1.0) < 1e-12][0]
    np.testing.assert_allclose(rod.local[:3, 3], [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rod.local[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=1e-12)


def test_every_trial_is_played_and_the_ghost_follows_the_reference(short_run):
    robot = p.load_robot("two_link")
    viewer = FakeViewer()
    scene = TrialScene(robot, viewer)
    scene.load()
    segments = timeline({"run": short_run}, None, fps=50.0, speed=1.0)
    assert [s.trial for s in segments] == [1, 2, 3]
    seen = []
    frames = play_trials(
        scene, segments, fps=50.0, sleep=lambda s: None, on_frame=lambda seg, t, err: seen.append((seg.trial, t, err))
    )
    assert frames == sum(len(s.samples) for s in segments) == len(seen)
    assert {k for k, _, _ in seen} == {1, 2, 3}
    # Each trial plays from t = 0 to its end.
    for k in (1, 2, 3):
        times = [t for kk, t, _ in seen if kk == k]
        assert times[0] == 0.0 and times[-1] == pytest.approx(1.0)
    # The ghost was placed at q_d = q − e for every frame: compare the last frame's ghost with FK.
    last = short_run.trials[-1]
    ghost = _fk(robot, last.q[-1] - last.e[-1])
    for j in scene.joints_with_geometry("ghost"):
        np.testing.assert_allclose(viewer.transforms[f"pdtilc/ghost/j{j}"][-1], ghost[j], atol=1e-12)
    qd = p.SinusoidReference.paper().position(1.0)
    np.testing.assert_allclose(last.q[-1] - last.e[-1], qd, atol=1e-12)
    # The error shown is the trial's max |e| at that sample.
    np.testing.assert_allclose(seen[-1][2], np.abs(last.e[-1]).max())


def test_animation_tracks_follow_forward_kinematics(short_run):
    robot = p.load_robot("two_link")
    viewer = FakeViewer()
    scene = TrialScene(robot, viewer)
    segments = timeline({"run": short_run}, [2], fps=20.0, speed=1.0)
    animation = build_animation(scene, segments, fps=20.0)
    clip = animation.clips["pdtilc/robot/j2"]
    trial = short_run.trials[1]
    frame = 7
    sample = segments[0].samples[frame]
    expected = _fk(robot, trial.q[sample])[2]
    np.testing.assert_allclose(clip.tracks["position"].values[frame], expected[:3, 3], atol=1e-12)
    quat = pin.Quaternion(expected[:3, :3])
    np.testing.assert_allclose(
        np.abs(np.dot(clip.tracks["quaternion"].values[frame], [quat.x, quat.y, quat.z, quat.w])), 1.0, atol=1e-12
    )
    gauge = animation.clips["pdtilc/gauge/bar"].tracks["scale"].values[frame]
    assert gauge[2] == pytest.approx(gauge_fraction(float(np.abs(trial.e[sample]).max())))
    assert len(clip.tracks["position"].frames) == len(segments[0].samples)


def test_gauge_is_logarithmic():
    assert gauge_fraction(1.0) == 1.0 and gauge_fraction(10.0) == 1.0
    assert gauge_fraction(1e-7) == 0.01 and gauge_fraction(0.0) == 0.01
    assert gauge_fraction(1e-3) == pytest.approx(4 / 7)


def test_trial_selection_is_checked(short_run):
    with pytest.raises(p.ParameterError, match=r"trial 9 does not exist in 'run': it has trials 1\.\.3"):
        timeline({"run": short_run}, [9], fps=10.0, speed=1.0)
    with pytest.raises(p.ParameterError, match="fps and speed must be > 0"):
        timeline({"run": short_run}, None, fps=10.0, speed=0.0)


def _decoded_commands(html: str) -> list[dict]:
    blobs = re.findall(r'^"([A-Za-z0-9+/=]+)",?$', html, flags=re.M)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_export_html_is_standalone_with_animation(short_run, tmp_path):
    path = export_html({"run": short_run}, tmp_path / "trials.html", speed=1.0)
    html = path.read_text()
    assert "new MeshCat.Viewer" in html and "http://" not in html.split("<script>")[0]
    commands = _decoded_commands(html)
    kinds = {c["type"] for c in commands}
    assert {"set_object", "set_transform", "set_animation", "set_property"} <= kinds
    anim = [c for c in commands if c["type"] == "set_animation"][0]
    paths = {a["path"] for a in anim["animations"]}
    assert "/meshcat/pdtilc/robot/j1" in paths and "/meshcat/pdtilc/ghost/j2" in paths
    assert sum(1 for p_ in paths if p_.startswith("/meshcat/pdtilc/labels/")) == 3  # one label per trial
    assert anim["options"]["play"] is False  # opens paused: the README says Animations → play


def test_view_html_and_paper_html_play_at_the_same_rate(short_run, tmp_path):
    """`pdtilc view --html` and `paper/run --html` (export_html's defaults) use one frame rate and speed."""
    from pdtilc_pin.app.cli import main

    short_run.save(tmp_path / "saved")
    assert main(["view", str(tmp_path / "saved"), "--html", str(tmp_path / "view.html")]) == 0
    export_html({"saved": short_run}, tmp_path / "paper.html")

    def frames(path):
        (anim,) = [c for c in _decoded_commands(path.read_text()) if c["type"] == "set_animation"]
        return [len(a["clip"]["tracks"][0]["times"].data) for a in anim["animations"]], anim["options"]  # float32 bytes

    assert frames(tmp_path / "view.html") == frames(tmp_path / "paper.html")


def test_saved_results_reload_with_their_robot(tmp_path, short_run):
    short_run.save(tmp_path / "case1")
    short_run.save(tmp_path / "case2")
    runs = load_results(tmp_path)
    assert list(runs) == ["Case 1", "Case 2"]
    assert robot_for_result(runs["Case 1"]).name == "two_link"
    with pytest.raises(p.ResultFormatError, match="no saved result"):
        load_results(tmp_path / "case1" / "nothing")


def test_view_cli_writes_html(tmp_path, short_run):
    from pdtilc_pin.app.cli import main

    short_run.save(tmp_path / "run")
    assert main(["view", str(tmp_path), "--trial", "3", "--html", str(tmp_path / "t.html")]) == 0
    commands = _decoded_commands((tmp_path / "t.html").read_text())
    labels = [c for c in commands if c["type"] == "set_object" and "/labels/" in c["path"]]
    assert len(labels) == 1


def test_live_server_smoke(short_run):
    """One real Meshcat server on localhost: the scene streams without error."""
    meshcat = pytest.importorskip("meshcat")
    from pdtilc_pin.app.visualize import view_live

    viewer = meshcat.Visualizer()
    try:
        assert viewer.url().startswith("http://127.0.0.1:")
        frames = view_live(
            {"run": short_run}, trials=[1], speed=4.0, fps=20.0, viewer=viewer, print_fn=lambda line: None
        )
        assert frames == 6  # 1 s at 4× speed, 20 fps: samples 0, 200, ..., 1000
    finally:
        viewer.window.server_proc.kill()
        viewer.window.server_proc.wait()


def test_view_finds_the_runs_that_pdtilc_run_writes(tmp_path, short_run):
    """`pdtilc run` saves into results/run/<config>/run/: `pdtilc view results/` must find it."""
    short_run.save(tmp_path / "results" / "run" / "two_link" / "run")
    short_run.save(tmp_path / "results" / "run" / "two_link" / "run_partial")  # a divergence's leftovers: not shown
    runs = load_results(tmp_path / "results")
    assert list(runs) == ["run/two_link/run"]
    assert len(runs["run/two_link/run"]) == 3


def test_view_refuses_runs_of_several_robots(tmp_path, short_run):
    import json

    short_run.save(tmp_path / "case1")
    short_run.save(tmp_path / "ur5" / "run")
    doc_path = tmp_path / "ur5" / "run" / "metrics.json"
    doc = json.loads(doc_path.read_text())
    doc["meta"]["robot"] = "ur5"
    doc_path.write_text(json.dumps(doc))
    with pytest.raises(p.ResultFormatError, match=r"runs of 2 robots \(two_link: Case 1; ur5: ur5/run\)"):
        load_results(tmp_path)


def _in_view(view, points, aspect=1.4):
    rel = np.asarray(points) - view.target[:, None]
    across, upward = view.right @ rel, view.up @ rel
    depth = view.distance - view.toward @ rel
    half = np.tan(np.radians(FIELD_OF_VIEW_DEG) / 2)
    return np.all(np.abs(upward) <= half * depth) and np.all(np.abs(across) <= half * aspect * depth)


def test_camera_faces_the_plane_of_motion():
    rng = np.random.default_rng(0)
    # A path in the x–z plane (the paper's arm): the camera looks along −y, a little from above.
    pts = np.vstack([rng.uniform(-1, 1, 200), np.zeros(200), rng.uniform(-0.5, 1.5, 200)])
    view = frame_view(pts)
    np.testing.assert_allclose(view.toward, np.array([0.0, -1.0, 0.2]) / np.hypot(1.0, 0.2), atol=1e-9)
    np.testing.assert_allclose(view.rotation() @ view.rotation().T, np.eye(3), atol=1e-12)
    assert np.linalg.det(view.rotation()) == pytest.approx(1.0)
    assert _in_view(view, pts)
    # A tilted plane: the view direction is its normal (projected to the horizontal), whatever the tilt.
    normal = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    a, b = np.array([1.0, -1.0, 0.0]) / np.sqrt(2), np.array([0.0, 0.0, 1.0])
    pts = (
        np.outer(a, rng.uniform(-1, 1, 300))
        + np.outer(b, rng.uniform(-1, 1, 300))
        + 0.01 * np.outer(normal, rng.standard_normal(300))
    )
    view = frame_view(pts + np.array([[2.0], [0.0], [1.0]]))
    assert abs(view.toward @ normal) > 0.97 and _in_view(view, pts + np.array([[2.0], [0.0], [1.0]]))
    # Motion in a horizontal plane: an oblique view from above, still framing every point.
    flat = np.vstack([rng.uniform(-1, 1, 200), rng.uniform(-1, 1, 200), np.full(200, 0.4)])
    view = frame_view(flat)
    assert view.toward[2] == pytest.approx(np.sin(np.radians(55.0))) and _in_view(view, flat)


def test_label_and_gauge_face_the_camera_and_sit_in_view(short_run):
    viewer = FakeViewer()
    robot = p.load_robot("two_link")
    scene = TrialScene(robot, viewer)
    from pdtilc_pin.app.visualize import _draw_static, _paths, scene_view

    segments = timeline({"run": short_run}, None, fps=20.0, speed=1.0)
    paths = _paths(scene, segments)
    view = scene_view(scene, segments, paths)
    scene.load()
    scene.place(view)
    _draw_static(scene, segments, paths, view)
    for node in ("pdtilc/labels/0", "pdtilc/gauge"):
        pose = viewer.transforms[node][-1]
        np.testing.assert_allclose(pose[:3, 1], -view.toward, atol=1e-12)  # the text face looks at the camera
        assert _in_view(view, pose[:3, 3:4])
    # The scene is moved so that the view's target is at meshcat's orbit centre, the world origin.
    np.testing.assert_allclose(viewer.transforms["pdtilc"][-1][:3, 3], -view.target, atol=1e-12)
    assert _in_view(view, np.hstack(paths))


def test_only_the_current_and_the_faded_previous_path_are_shown(short_run):
    viewer = FakeViewer()
    scene = TrialScene(p.load_robot("two_link"), viewer)
    segments = timeline({"run": short_run}, None, fps=10.0, speed=1.0)
    animation = build_animation(scene, segments, fps=10.0)
    starts = np.cumsum([0] + [len(s.samples) for s in segments])

    def shown(node, frame):
        track = animation.clips[f"pdtilc/{node}"].tracks["scale"]
        scale = np.interp(frame, track.frames, [v[0] for v in track.values])
        return scale > 0.5

    for idx in range(len(segments)):
        frame = int(starts[idx]) + 1  # inside segment idx
        current = [k for k in range(len(segments)) if shown(f"paths/{k}/current", frame)]
        previous = [k for k in range(len(segments)) if shown(f"paths/{k}/previous", frame)]
        assert current == [idx] and previous == ([idx - 1] if idx else [])
    # After the end (meshcat holds the last frame), the last trial's label and path stay shown.
    end = int(starts[-1]) - 1
    assert shown(f"labels/{len(segments) - 1}", end) and shown(f"paths/{len(segments) - 1}/current", end)
    assert not shown("labels/0", end)


def test_html_animation_is_packed_as_float32_arrays(short_run, tmp_path):
    html = export_html({"run": short_run}, tmp_path / "t.html", speed=1.0).read_text()
    anim = [c for c in _decoded_commands(html) if c["type"] == "set_animation"][0]
    clip = next(a["clip"] for a in anim["animations"] if a["path"] == "/meshcat/pdtilc/robot/j2")
    track = next(t for t in clip["tracks"] if t["name"] == ".position")
    assert "keys" not in track and track["times"].type == 0x17 and track["values"].type == 0x17
    times = np.frombuffer(track["times"].data, dtype=np.float32)
    values = np.frombuffer(track["values"].data, dtype=np.float32).reshape(-1, 3)
    segments = timeline({"run": short_run}, None, fps=20.0, speed=1.0)
    expected = build_animation(TrialScene(p.load_robot("two_link"), FakeViewer()), segments, 20.0)
    ref = expected.clips["pdtilc/robot/j2"].tracks["position"]
    np.testing.assert_array_equal(times, np.asarray(ref.frames, dtype=np.float32))
    np.testing.assert_allclose(values, np.asarray(ref.values), atol=1e-6)
