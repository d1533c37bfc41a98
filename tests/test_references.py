"""Reference types: continuity, config, bad CSVs, limit checks, degenerate URDF limits, metadata, learning."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.app.config import SECTIONS, parse_config
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.exceptions import ConfigError, DegenerateLimitsWarning, ReferenceLimitError
from pdtilc_pin.references import (
    REFERENCES,
    CsvReference,
    MinJerkReference,
    SampledReference,
    WaypointReference,
    check_reference_limits,
    describe_reference,
    reference_config_keys,
    reference_config_types,
    reference_from_dict,
    register_reference,
)
from pdtilc_pin.references.sinusoid import default_reference
from pdtilc_pin.resources import example_robot_data_dir
from pdtilc_pin.results import saved_reference
from pdtilc_pin.robot import degenerate_limits, joint_ranges

UR5_HOME = [0.0, -1.5, 1.2, -1.2, -1.5, 0.0]


def _home(robot):
    return np.zeros(robot.nv) if robot.name == "two_link" else np.array(UR5_HOME)


def _write_csv(robot, path, *, T=3.0, rows=31, scale=1.0):
    """Samples of q_d = home + a·sin²(π t/T)·cos(j), columns in reverse joint order."""
    t = np.linspace(0.0, T, rows)
    amp = np.linspace(0.4, 0.2, robot.nv) * scale
    q = _home(robot) + amp * (np.sin(np.pi * t / T) ** 2)[:, None] * np.cos(np.arange(robot.nv))[None, :]
    names = list(robot.joint_names)[::-1]
    lines = [",".join(["time", *names])]
    lines += [
        ",".join([f"{t[i]:.9f}"] + [f"{q[i, robot.joint_names.index(n)]:.9f}" for n in names]) for i in range(rows)
    ]
    path.write_text("\n".join(lines) + "\n")
    return t, q


def _reference_tables(robot, tmp_path):
    home = _home(robot)
    _write_csv(robot, tmp_path / f"{robot.name}.csv")
    return {
        "sinusoid": {},
        "waypoints": {
            "type": "waypoints",
            "times": [0.0, 1.0, 2.0, 3.0],
            "positions": [list(home), list(home + 0.3), list(home - 0.2), list(home)],
        },
        "csv": {"type": "csv", "file": f"{robot.name}.csv"},
        "min_jerk": {"type": "min_jerk", "start": list(home), "goal": list(home + 0.4), "move_time": 2.0},
    }


# -- registry and config -------------------------------------------------------------------


def test_registry_holds_every_type_and_the_config_reads_it():
    assert reference_config_types() == ("sinusoid", "waypoints", "csv", "min_jerk")
    assert set(REFERENCES) == {"sinusoid", "waypoints", "csv", "min_jerk", "sampled"}
    for cls in REFERENCES.values():
        assert isinstance(cls.name, str) and REFERENCES[cls.name] is cls
    assert set(reference_config_keys()) == {k for c in REFERENCES.values() for k in c.keys}
    assert SECTIONS["reference"] == ("type", "check_limits", *reference_config_keys())


def test_unknown_type_and_foreign_keys_are_refused_with_the_valid_ones():
    with pytest.raises(ConfigError, match=re.escape("'sinusoid', 'waypoints', 'csv', 'min_jerk'; got 'spline'")):
        parse_config({"robot": {"source": "two_link"}, "reference": {"type": "spline"}})
    with pytest.raises(
        ConfigError,
        match=re.escape(
            "reference.times is not a key of reference type 'min_jerk'; its keys are: "
            "start, goal, move_time, start_time, units"
        ),
    ):
        parse_config({"robot": {"source": "two_link"}, "reference": {"type": "min_jerk", "times": [0, 1]}})
    with pytest.raises(ConfigError, match=re.escape("reference.move_time is required: the duration of the move [s]")):
        parse_config({"robot": {"source": "two_link"}, "reference": {"type": "min_jerk", "goal": [0.1]}})
    with pytest.raises(
        ConfigError, match=re.escape("reference.times must increase strictly; entry 3 is 1.0 after 2.0")
    ):
        parse_config(
            {
                "robot": {"source": "two_link"},
                "reference": {"type": "waypoints", "times": [0, 2, 1], "positions": [[0, 0]] * 3},
            }
        )


def test_a_user_type_registers_and_is_read_from_a_config(tmp_path):
    class Ramp:
        """q_d = rate·t² / 2 on every joint (a test type)."""

        name = "test_ramp"
        keys = ("rate",)

        def __init__(self, rate, n):
            self.rate, self.n = rate, n

        @classmethod
        def parse_params(cls, table, path="reference"):
            return {"rate": float(table.get("rate", 0.1))}

        @classmethod
        def from_params(cls, params, *, robot, base_dir=None, path="reference"):
            return cls(cls.parse_params(params, path)["rate"], robot.nv)

        def position(self, t):
            return np.full(self.n, 0.5 * self.rate * t**2)

        def velocity(self, t):
            return np.full(self.n, self.rate * t)

        def acceleration(self, t):
            return np.full(self.n, self.rate)

        def to_dict(self):
            return {"rate": self.rate, "n": self.n}

        @classmethod
        def from_dict(cls, doc):
            return cls(doc["rate"], doc["n"])

    register_reference(Ramp)
    try:
        config = parse_config({"robot": {"source": "two_link"}, "reference": {"type": "test_ramp", "rate": 0.2}})
        exp = build_experiment(config)
        assert isinstance(exp.reference, Ramp) and exp.reference.rate == 0.2
        back = reference_from_dict(describe_reference(exp.reference, np.linspace(0, 1, 3)))
        assert isinstance(back, Ramp) and back.rate == 0.2
        with pytest.raises(p.ParameterError, match="already registered"):
            register_reference(type("Other", (Ramp,), {}))
    finally:
        del REFERENCES["test_ramp"]
    with pytest.raises(p.ParameterError, match="lacks parse_params, from_params, to_dict, from_dict"):
        register_reference(type("Bare", (), {"name": "bare", "keys": ()}))


# -- continuity ----------------------------------------------------------------------------


def _all_types(robot, tmp_path):
    tables = _reference_tables(robot, tmp_path)
    built = {
        kind: p.references.reference_class(table.get("type", "sinusoid")).from_params(
            {k: v for k, v in table.items() if k != "type"}, robot=robot, base_dir=tmp_path
        )
        for kind, table in tables.items()
    }
    home = _home(robot)
    built["waypoints_with_velocities"] = WaypointReference(
        [0.0, 1.0, 2.5], [home, home + 0.3, home], [np.zeros(robot.nv), np.full(robot.nv, 0.2), np.zeros(robot.nv)]
    )
    t = np.linspace(0.0, 3.0, 61)
    q = home + 0.2 * np.sin(t)[:, None]
    built["sampled_free"] = SampledReference(t, q, ends="free")
    built["sampled_exact"] = SampledReference(
        t, q, 0.2 * np.cos(t)[:, None] * np.ones(robot.nv), -0.2 * np.sin(t)[:, None] * np.ones(robot.nv)
    )
    return built


@pytest.mark.parametrize("robot_name", ["two_link", "ur5"])
def test_every_type_is_c2_and_its_derivatives_are_the_finite_differences(robot_name, tmp_path):
    robot = p.load_robot(robot_name)
    for kind, ref in _all_types(robot, tmp_path).items():
        h = 1e-5
        free_ends = kind in ("sampled_free", "sampled_exact")  # not at rest at t = 0, 3 s: C² only inside
        t = np.linspace(h, 3.0 - h, 1201) if free_ends else np.linspace(-0.3, 3.6, 1201)
        q, v, a = ref.sample(t)
        qp, vp, _ = ref.sample(t + h)
        qm, vm, _ = ref.sample(t - h)
        np.testing.assert_allclose((qp - qm) / (2 * h), v, atol=1e-6, err_msg=kind)
        np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=2e-4 * max(1.0, np.abs(a).max()), err_msg=kind)
        # No jump at the knots, nor where a hold starts or ends: C².
        knots = np.unique(np.r_[getattr(ref, "times", []), 0.0, 2.0, 2.5, 3.0])
        if free_ends:
            knots = knots[(knots > 0.0) & (knots < 3.0)]
        for d, (lo, hi) in enumerate(zip(ref.sample(knots - 1e-9), ref.sample(knots + 1e-9))):
            assert np.abs(hi - lo).max() < 1e-6, (kind, d)
        # The samples are reproduced, the single-time methods agree with sample().
        if isinstance(ref, SampledReference):
            np.testing.assert_allclose(ref.sample(ref.times)[0], ref.positions, atol=1e-12, err_msg=kind)
        np.testing.assert_allclose(ref.position(1.3), ref.sample(np.array([1.3]))[0][0], atol=1e-15)
        np.testing.assert_allclose(ref.acceleration(1.3), ref.sample(np.array([1.3]))[2][0], atol=1e-15)


def test_two_waypoints_are_the_minimum_jerk_move():
    wp = WaypointReference([0.0, 2.0], [[0.0, 1.0], [1.0, -1.0]])
    mj = MinJerkReference([0.0, 1.0], [1.0, -1.0], 2.0)
    t = np.linspace(-0.5, 2.5, 301)
    for a, b in zip(wp.sample(t), mj.sample(t)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    # Closed form at the midpoint: q = q0 + Δ/2, q̇ = Δ·30/16/T, q̈ = 0.
    q, v, acc = mj.sample(np.array([1.0]))
    np.testing.assert_allclose(q[0], [0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(v[0], np.array([1.0, -2.0]) * 1.875 / 2.0, atol=1e-15)
    np.testing.assert_allclose(acc[0], 0.0, atol=1e-15)


# -- CSV -----------------------------------------------------------------------------------


def test_csv_columns_match_by_name_and_samples_need_not_be_on_the_grid(tmp_path):
    robot = p.load_robot("ur5")
    t, q = _write_csv(robot, tmp_path / "traj.csv", rows=23)  # dt = 3/22 s: not on any simulation grid
    ref = CsvReference.from_params({"file": "traj.csv"}, robot=robot, base_dir=tmp_path)
    np.testing.assert_allclose(ref.sample(t)[0], q, atol=1e-8)
    assert ref.joint_names == robot.joint_names and ref.file == "traj.csv" and len(ref.sha256) == 64
    deg = tmp_path / "deg.csv"
    deg.write_text(
        "t," + ",".join(robot.joint_names) + "\n" + "\n".join(f"{x:g}," + ",".join(["10"] * 6) for x in (0, 1)) + "\n"
    )
    in_deg = CsvReference.from_params({"file": "deg.csv", "units": "deg"}, robot=robot, base_dir=tmp_path)
    np.testing.assert_allclose(in_deg.positions, np.radians(10.0), atol=1e-15)


BAD_CSV = {
    "missing column": (
        "time,joint1\n0,0\n1,0.1\n",
        "bad.csv: no column for joints ['joint2']; the CSV's joint columns are ['joint1'] and robot 'two_link' "
        "has joints ['joint1', 'joint2']",
    ),
    "unknown column": (
        "time,joint1,joint2,elbow\n0,0,0,0\n1,0.1,0,0\n",
        "bad.csv: columns ['elbow'] are not joints of the robot; the CSV's joint columns are ['joint1', 'joint2', "
        "'elbow'] and robot 'two_link' has joints ['joint1', 'joint2']",
    ),
    "non-monotone time": (
        "time,joint2,joint1\n0,0,0\n1,0.1,0\n1,0.2,0\n",
        "bad.csv, line 4: time 1.0 s does not follow 1.0 s; times must increase strictly",
    ),
    "NaN": ("time,joint1,joint2\n0,0,0\n1,nan,0\n", "bad.csv, line 3, column 'joint1': 'nan' is not a finite number"),
    "too few rows": ("time,joint1,joint2\n0,0,0\n", "bad.csv: 1 data row; the trajectory needs at least 2"),
    "degrees read as rad": (
        "t,joint1,joint2\n0,0,0\n1,30,45\n2,0,0\n",
        "bad.csv: column 'joint1' reaches 30 rad, outside the joint's limits [-12.57, 12.57] rad, but fits them as "
        'degrees; if the file is in degrees, set reference.units = "deg"',
    ),
    "no time column": (
        "joint1,joint2\n0,0\n",
        "bad.csv, line 1: the first column must be the time [s], named 't' or 'time'; got 'joint1'",
    ),
    "not a number": ("time,joint1,joint2\n0,0,zero\n", "bad.csv, line 2, column 'joint2': 'zero' is not a number"),
    "late start": (
        "# comment\ntime,joint1,joint2\n0.5,0,0\n1,0,0\n",
        "bad.csv, line 3: the first time is 0.5 s; it must be 0",
    ),
    "short row": ("time,joint1,joint2\n0,0,0\n1,0\n", "bad.csv, line 3: 2 values; the header has 3 columns"),
}


@pytest.mark.parametrize("case", list(BAD_CSV))
def test_bad_csv_is_refused_with_the_exact_message(case, tmp_path):
    text, message = BAD_CSV[case]
    (tmp_path / "bad.csv").write_text(text)
    robot = p.load_robot("two_link")
    with pytest.raises(ConfigError) as err:
        CsvReference.from_params({"file": "bad.csv"}, robot=robot, base_dir=tmp_path)
    assert str(err.value) == message


def test_bad_csv_keys_are_refused_when_the_config_is_read():
    base = {"robot": {"source": "two_link"}}
    with pytest.raises(ConfigError) as err:
        parse_config({**base, "reference": {"type": "csv", "file": "a.csv", "units": "degrees"}})
    assert str(err.value) == "reference.units must be one of 'rad', 'deg'; got 'degrees'"
    with pytest.raises(ConfigError) as err:
        parse_config({**base, "reference": {"type": "csv"}})
    assert str(err.value) == "reference.file is required: the CSV file (header: time, then one column per joint)"


def test_a_relative_csv_path_is_read_from_the_config_folder(tmp_path, monkeypatch):
    robot = p.load_robot("two_link")
    (tmp_path / "cfg").mkdir()
    _write_csv(robot, tmp_path / "cfg" / "traj.csv")
    cfg = tmp_path / "cfg" / "run.toml"
    cfg.write_text('[robot]\nsource = "two_link"\n[reference]\ntype = "csv"\nfile = "traj.csv"\n')
    monkeypatch.chdir(tmp_path)
    from pdtilc_pin.app.config import load_config

    exp = build_experiment(load_config(cfg))
    assert isinstance(exp.reference, CsvReference) and exp.reference.file == "traj.csv"
    with pytest.raises(ConfigError, match="reference.file: CSV file not found: .*nowhere.csv"):
        build_experiment(
            parse_config({"robot": {"source": "two_link"}, "reference": {"type": "csv", "file": "nowhere.csv"}})
        )


# -- limits --------------------------------------------------------------------------------


def test_limit_violations_name_joint_time_value_and_limit():
    robot = p.load_robot("ur5")
    home = np.array(UR5_HOME)
    times = np.linspace(0.0, 3.0, 3001)
    # Position: the elbow (limits ±π) sent to 3.3 rad.
    over = home.copy()
    over[2] = 3.3
    with pytest.raises(ReferenceLimitError) as err:
        check_reference_limits(robot, MinJerkReference(home, over, 2.0), times)
    assert str(err.value) == (
        "reference outside the position limit of joint 'elbow_joint' at t = 1.558 s: position 3.14183 rad is beyond "
        "the upper limit 3.14159 rad (change the reference, or set [reference] check_limits = false to run anyway)"
    )
    assert (err.value.joint, err.value.kind) == ("elbow_joint", "position")

    # Closed form: q = 1.2 + 2.1·p(t/2) first passes π between the grid times 1.557 s and 1.558 s.
    def jerk(s):
        return 10 * s**3 - 15 * s**4 + 6 * s**5

    assert 1.2 + 2.1 * jerk(1.557 / 2) < np.pi < 1.2 + 2.1 * jerk(1.558 / 2)
    # Velocity: the shoulder pan joint 4 rad in 1 s peaks at 1.875·4 = 7.5 rad/s > 3.15 rad/s.
    fast = home.copy()
    fast[0] = 4.0
    with pytest.raises(ReferenceLimitError) as err:
        check_reference_limits(robot, MinJerkReference(home, fast, 1.0), times)
    assert str(err.value) == (
        "reference outside the velocity limit of joint 'shoulder_pan_joint' at t = 0.204 s: velocity 3.16423 rad/s "
        "exceeds the limit ±3.15 rad/s (change the reference, or set [reference] check_limits = false to run anyway)"
    )
    assert 120 * 0.203**2 * 0.797**2 < 3.15 < 120 * 0.204**2 * 0.796**2 == pytest.approx(3.16423, abs=1e-5)
    # Torque: shaking the shoulder lift at 30 rad/s by 0.1 rad stays under 3.15 rad/s but needs > 150 N·m.
    shake = p.SinusoidReference(amplitude=[0, 0.1, 0, 0, 0, 0], omega=30.0, offset=home)
    with pytest.raises(ReferenceLimitError) as err:
        check_reference_limits(robot, shake, times)
    assert str(err.value) == (
        "reference outside the torque limit of joint 'shoulder_lift_joint' at t = 0.017 s: inverse-dynamics torque "
        "-157.299 N·m exceeds the limit ±150 N·m (change the reference, or set [reference] check_limits = false to "
        "run anyway)"
    )
    # The value is the RNEA torque M(q)·q̈ + C(q, q̇)·q̇ + g(q) at that time.
    q, v, a = shake.sample(np.array([err.value.time]))
    assert robot.inverse_dynamics(q[0], v[0], a[0])[1] == pytest.approx(err.value.value, rel=1e-12)


def test_the_experiment_refuses_a_violating_reference_unless_told_not_to_check():
    table = {"type": "min_jerk", "start": UR5_HOME, "goal": [4.0, *UR5_HOME[1:]], "move_time": 1.0}
    doc = {"robot": {"source": "ur5"}, "reference": table, "run": {"trials": 1, "duration": 2.0}}
    with pytest.raises(ReferenceLimitError, match="velocity limit of joint 'shoulder_pan_joint'"):
        build_experiment(parse_config(doc))
    exp = build_experiment(parse_config({**doc, "reference": {**table, "check_limits": False}}))
    assert "reference limit check off (reference.check_limits = false)" in exp.notes


def _double_pendulum():
    erd = example_robot_data_dir()
    path = None if erd is None else erd / "robots" / "double_pendulum_description" / "urdf" / "double_pendulum.urdf"
    if path is None or not path.is_file():
        pytest.skip("example-robot-data's double_pendulum is not installed")
    return p.load_robot(path)


def test_degenerate_urdf_limits_warn_and_the_defaults_still_move_the_arm():
    robot = _double_pendulum()
    assert degenerate_limits(robot) == (["joint1", "joint2"], ["joint1", "joint2"])
    with pytest.warns(DegenerateLimitsWarning) as record:
        lower, upper, span = joint_ranges(robot)
        ref = default_reference(robot)
    messages = {str(w.message) for w in record}
    assert messages == {
        "robot 'double_pendulum': joints ['joint1', 'joint2'] have lower = upper position limits in the URDF; "
        "treating them as unbounded: the defaults use a ±π rad range around 0 and the reference limit check skips "
        "them",
        "robot 'double_pendulum': joints ['joint1', 'joint2'] have a zero (or missing) velocity limit in the URDF; "
        "the defaults assume 2 rad/s and the reference limit check skips them",
    }
    np.testing.assert_allclose(lower, -np.pi)
    np.testing.assert_allclose(upper, np.pi)
    # A moving default: A = min(0.15·2π, 0.5) = 0.5 rad, ω ≤ 0.25·2/0.5 = 1 rad/s.
    np.testing.assert_allclose(ref.amplitude, 0.5)
    np.testing.assert_allclose(ref.omega, [1.0, 0.7])
    # And the limit check does not refuse it (no usable limit on these joints).
    check_reference_limits(robot, ref, np.linspace(0.0, 5.0, 501))
    # End to end: a config naming only the URDF builds a moving reference, and says why.
    with pytest.warns(DegenerateLimitsWarning):
        exp = build_experiment(parse_config({"robot": {"source": str(robot.urdf_path)}}))
    np.testing.assert_allclose(exp.reference.amplitude, 0.5)
    assert (
        "degenerate URDF limits (treated as absent): lower = upper on ['joint1', 'joint2'], "
        "zero velocity on ['joint1', 'joint2']"
    ) in exp.notes


def test_a_sane_urdf_gives_no_degenerate_warning():
    robot = p.load_robot("ur5")
    assert degenerate_limits(robot) == ([], [])
    with warnings.catch_warnings():
        warnings.simplefilter("error", DegenerateLimitsWarning)
        default_reference(robot)


# -- metadata, save, load, view ------------------------------------------------------------


@pytest.mark.parametrize("kind", ["waypoints", "csv"])
def test_a_saved_run_rebuilds_its_reference_and_views(kind, tmp_path):
    from pdtilc_pin.app.visualize import export_html, load_results

    robot = p.load_robot("ur5")
    table = _reference_tables(robot, tmp_path)[kind]
    doc = {
        "robot": {"source": "ur5"},
        "reference": table,
        "surface": {"Ts": 0.5},
        "run": {"trials": 2, "duration": 1.0},
    }
    config = parse_config(doc, source_file=str(tmp_path / "run.toml"))
    exp, result = run_experiment(config, progress=False)
    result.save(tmp_path / "out" / "run")
    (tmp_path / f"{robot.name}.csv").unlink()  # the saved run no longer needs the file
    loaded = load_results(tmp_path / "out")["run"]
    meta_ref = loaded.meta["reference"]
    assert meta_ref["type"] == kind
    if kind == "csv":
        assert meta_ref["file"] == "ur5.csv" and meta_ref["sha256"] == exp.reference.sha256
    ref = saved_reference(loaded.meta)
    assert type(ref) is type(exp.reference)
    trial = loaded.trials[-1]
    np.testing.assert_allclose(ref.sample(trial.t)[0], trial.q - trial.e, atol=1e-12)
    page = export_html(load_results(tmp_path / "out"), tmp_path / "view.html")
    assert page.stat().st_size > 10_000


def test_a_user_reference_is_stored_by_name_and_samples():
    class Wave:
        def position(self, t):
            return np.array([np.sin(2 * t), 0.5 * np.cos(t)])

        def velocity(self, t):
            return np.array([2 * np.cos(2 * t), -0.5 * np.sin(t)])

        def acceleration(self, t):
            return np.array([-4 * np.sin(2 * t), -0.5 * np.cos(t)])

    robot = p.load_robot("two_link")
    result = p.run_ilc(
        robot, Wave(), p.PredefinedTimeSurface.paper(Ts=0.2), p.PDTypeILC.paper(), trials=1, duration=0.4, seed=1
    )
    meta = result.meta["reference"]
    assert meta["type"] == "sampled" and meta["source"].endswith(
        "test_a_user_reference_is_stored_by_name_and_samples.<locals>.Wave"
    )
    assert len(meta["times"]) == 401
    ref = saved_reference(result.meta)
    t = result.trials[0].t
    q, v, a = ref.sample(t)
    np.testing.assert_allclose(q, result.trials[0].q - result.trials[0].e, atol=1e-12)
    np.testing.assert_allclose(a[:, 0], -4 * np.sin(2 * t), atol=1e-12)
    # Between the grid points the quintic Hermite interpolant is close to the original.
    mid = t[:-1] + 5e-4
    np.testing.assert_allclose(ref.sample(mid)[0][:, 0], np.sin(2 * mid), atol=1e-12)


def test_an_old_sinusoid_description_still_rebuilds():
    doc = {"type": "SinusoidReference", "amplitude": [1.0], "omega": [3.0], "phase": [0.0], "offset": [0.0]}
    ref = saved_reference({"reference": doc})
    assert isinstance(ref, p.SinusoidReference) and ref.omega[0] == 3.0
    with pytest.raises(p.ResultFormatError, match="does not describe its reference"):
        saved_reference({"reference": "<__main__.MinJerk object at 0x7f>"})


# -- learning ------------------------------------------------------------------------------


@pytest.mark.parametrize("robot_name", ["two_link", "ur5"])
@pytest.mark.parametrize("kind", ["sinusoid", "waypoints", "csv", "min_jerk"])
def test_each_type_learns(kind, robot_name, tmp_path):
    """Mean |e| over [Ts, T] falls ≥ 100× within 5 trials (and ≥ 10× by the 5th).

    The after-Ts error reaches a floor of 1e-7 to 3e-5 rad that varies from trial to
    trial, so the 100× drop is asserted for the best of trials 2–5, and the 5th trial
    for a 10× drop.
    """
    robot = p.load_robot(robot_name)
    doc = {
        "robot": {"source": robot_name},
        "reference": _reference_tables(robot, tmp_path)[kind],
        "surface": {"Ts": 1.5},
        "run": {"trials": 5, "duration": 3.5, "seed": 0},
        "initial_state": {"position_fraction": 0.05, "velocity_fraction": 0.05},
    }
    _, result = run_experiment(parse_config(doc, source_file=str(tmp_path / "run.toml")), progress=False)
    mae = result.mae_after_ts.mean(axis=1)
    assert mae[1:].min() <= mae[0] / 100, mae
    assert mae[-1] <= mae[0] / 10, mae


def test_the_readme_custom_reference_runs_and_is_saved_by_its_samples(tmp_path, monkeypatch):
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("## References", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    monkeypatch.chdir(tmp_path)
    scope: dict = {"__name__": "__main__"}
    exec(compile(code, "README.md", "exec"), scope)
    result = p.ILCResult.load(tmp_path / "circle_run")
    meta = result.meta["reference"]
    assert meta["type"] == "sampled" and meta["source"] == "__main__.Circle"
    trial = result.trials[-1]
    np.testing.assert_allclose(saved_reference(result.meta).sample(trial.t)[0], trial.q - trial.e, atol=1e-12)
    mae = result.mae_after_ts.mean(axis=1)
    assert mae[-1] < mae[0] / 100, mae  # 3.5e-4 → 3.7e-7 rad when written


def test_waypoint_and_min_jerk_keys_in_degrees_and_defaults():
    robot = p.load_robot("ur5")
    rad = {"times": [0.0, 1.0, 2.0], "positions": [UR5_HOME, [0.3, -1.2, 1.0, -1.0, -1.2, 0.2], UR5_HOME]}
    deg = {
        "times": rad["times"],
        "positions": np.degrees(rad["positions"]).tolist(),
        "velocities": [[0.0] * 6, [5.0] * 6, [0.0] * 6],
        "units": "deg",
    }
    a = WaypointReference.from_params(rad, robot=robot)
    b = WaypointReference.from_params(deg, robot=robot)
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-12)
    np.testing.assert_allclose(b.velocity(1.0), np.radians(5.0), atol=1e-12)
    assert b.velocities is not None and a.velocities is None
    with pytest.raises(ConfigError) as err:
        WaypointReference.from_params({**rad, "positions": [[0.0, 0.0]] * 3}, robot=robot)
    assert str(err.value) == (
        "reference.positions rows have 2 entries; robot 'ur5' has 6 joints ['shoulder_pan_joint', "
        "'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint', 'wrist_2_joint', 'wrist_3_joint']"
    )
    mj = MinJerkReference.from_params({"goal": [10.0], "move_time": 2.0, "units": "deg"}, robot=robot)
    np.testing.assert_allclose(mj.start, p.robot.home_configuration(robot))
    np.testing.assert_allclose(mj.goal, np.radians(10.0))
    np.testing.assert_allclose(mj.position(5.0), mj.goal)
    with pytest.raises(ConfigError) as err:
        MinJerkReference.from_params({"goal": [0.1, 0.2], "move_time": 2.0}, robot=robot)
    assert str(err.value) == "reference.goal has 2 entries; the robot has 6 joints (give 1 or 6)"
