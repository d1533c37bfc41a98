"""Config files: every bad key is named; the shipped paper config is the paper's experiment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.app.config import load_config, parse_config, shipped_configs
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.app.paper import run_paper_case


def _cfg(**sections):
    doc = {"robot": {"source": "two_link"}}
    for name, table in sections.items():
        doc.setdefault(name, {}).update(table)
    return doc


@pytest.mark.parametrize(
    "doc, key, allowed",
    [
        ({}, "robot.source", "a shipped name"),
        (_cfg(run={"trails": 3}), "run.trails", "trials, duration, dt, seed, engine"),
        ({"robot": {"source": "two_link"}, "runn": {}}, "[runn]", "robot, reference, surface"),
        (_cfg(run={"trials": "ten"}), "run.trials", "must be an integer, got str 'ten'"),
        (_cfg(run={"trials": 0}), "run.trials", "must be >= 1, got 0"),
        (_cfg(run={"trials": 2.5}), "run.trials", "must be an integer"),
        (_cfg(run={"duration": -1.0}), "run.duration", "must lie in (0.0, inf]"),
        (_cfg(run={"duration": 10.0, "dt": 0.003}), "run.duration", "whole number of run.dt"),
        (_cfg(run={"engine": "gpu"}), "run.engine", "'auto', 'compiled', 'python'"),
        (_cfg(run={"seed": -3}), "run.seed", "non-negative integer"),
        (_cfg(surface={"lam": 1.0}), "surface.lam", "must lie in (0.0, 1.0)"),
        (_cfg(surface={"lam": "half"}), "surface.lam", "finite number, got str"),
        (_cfg(surface={"Ts": 12.0}), "surface.Ts", "shorter than run.duration = 10.0"),
        (_cfg(surface={"alpha": 0}), "surface.alpha", "must lie in (0.0, inf]"),
        (_cfg(surface={"eps": -1e-3}), "surface.eps", "must lie in [0.0, inf]"),
        (_cfg(gains={"H1": [1.0, 2.0]}), "gains.H1 and gains.H2", "give both"),
        (_cfg(gains={"H1": [[1.0, 2.0], [1.0]], "H2": [1.0, 1.0]}), "gains.H1", "same length"),
        (_cfg(gains={"H1": "big", "H2": [1.0, 1.0]}), "gains.H1", "list of numbers"),
        (_cfg(gains={"margin": 0.1}), "gains.margin", "(0.5, inf]"),
        (_cfg(reference={"preset": "circle"}), "reference.preset", "'auto', 'paper'"),
        (_cfg(reference={"amplitude": []}), "reference.amplitude", "non-empty list"),
        (_cfg(robot={"gravity": [0, 0]}), "robot.gravity", "must have 3 entries"),
        (_cfg(robot={"locked_joints": "joint1"}), "robot.locked_joints", "list of joint names"),
        (_cfg(initial_state={"mode": "explicit"}), "initial_state.mode", "needs initial_state.states"),
        (
            _cfg(initial_state={"mode": "explicit", "states": [[0, 0, 0, 0]]}),
            "initial_state.states",
            "run.trials = 5 needs one per trial",
        ),
        (_cfg(initial_state={"position_fraction": 2.0}), "initial_state.position_fraction", "[0.0, 1.0]"),
        (_cfg(disturbance={"type": "wind"}), "disturbance.type", "'none', 'paper', 'sinusoid'"),
        (_cfg(disturbance={"type": "sinusoid"}), "disturbance.type", "needs disturbance.amplitude"),
        (_cfg(output={"html": "yes"}), "output.html", "true or false"),
        ({"robot": "ur5"}, "[robot]", "must be a table"),
    ],
    ids=lambda x: x if isinstance(x, str) and "." in x or isinstance(x, str) and x.startswith("[") else None,
)
def test_bad_config_names_the_key(doc, key, allowed):
    with pytest.raises(p.ConfigError) as info:
        parse_config(doc)
    message = str(info.value)
    assert key in message and allowed in message, message


@pytest.mark.parametrize(
    "doc, key",
    [
        (_cfg(reference={"amplitude": [0.1, 0.2, 0.3]}), "reference.amplitude has 3 entries; the robot has 2"),
        (_cfg(gains={"H1": [1.0, 1.0, 1.0], "H2": [9.0, 9.0, 9.0]}), "gains.H1 is sized for 3 joints"),
        (_cfg(gains={"H1": [1.0, -1.0], "H2": [9.0, 9.0]}), "gain gains.H1 must be positive definite"),
        (_cfg(disturbance={"type": "sinusoid", "amplitude": [1.0, 2.0, 3.0]}), "disturbance: SinusoidDisturbance"),
        ({"robot": {"source": "ur5"}, "reference": {"preset": "paper"}}, "reference.preset = 'paper'"),
        ({"robot": {"source": "ur5"}, "disturbance": {"type": "paper"}}, "disturbance.type = 'paper'"),
        (_cfg(initial_state={"mode": "explicit", "states": [[0.0, 0.0]] * 5}), "initial_state.states must be 5 rows"),
    ],
)
def test_config_checked_against_the_robot(doc, key):
    with pytest.raises(p.ConfigError, match=None) as info:
        build_experiment(parse_config(doc))
    assert key in str(info.value), str(info.value)


def test_unknown_robot_in_config():
    with pytest.raises(p.UnknownRobotError, match="unknown robot 'ur55'"):
        build_experiment(parse_config({"robot": {"source": "ur55"}}))


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(p.ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\nsource = 1\n")
    with pytest.raises(p.ConfigError, match="not valid TOML"):
        load_config(bad)


def test_shipped_paper_config_is_the_paper_experiment():
    configs = shipped_configs()
    assert {"paper", "paper_case2"} <= set(configs)
    for name, case in (("paper", 1), ("paper_case2", 2)):
        config = load_config(configs[name]).with_overrides(trials=3)
        _, result = run_experiment(config, progress=None)
        expected = run_paper_case(case, trials=3)
        for a, b in zip(result.trials, expected.trials):
            np.testing.assert_array_equal(a.u, b.u)
            np.testing.assert_array_equal(a.x0, b.x0)


def test_relative_urdf_path_resolves_against_the_config(tmp_path):
    urdf = p.TwoLinkArm.paper().variant(m2=7.0).write_urdf(tmp_path / "arm.urdf")
    (tmp_path / "exp.toml").write_text('[robot]\nsource = "arm.urdf"\n[run]\ntrials = 1\nduration = 1.0\n')
    exp = build_experiment(load_config(tmp_path / "exp.toml"))
    assert exp.robot.urdf_path == urdf
    assert exp.robot.total_mass == pytest.approx(17.0)


def test_overrides_are_revalidated():
    config = parse_config(_cfg(surface={"Ts": 8.0}, run={"duration": 20.0}))
    # The message names the command-line option, not the file's key (docs/conventions.md).
    with pytest.raises(p.ConfigError, match="surface.Ts = 8.0 s must be shorter than --duration 5.0 s") as err:
        config.with_overrides(duration=5.0)
    assert "run.duration = " not in str(err.value) and "value for run.duration" in str(err.value)
    with pytest.raises(p.ConfigError, match=r"run.duration = 20.0 s must be a whole number of --dt 0.003 s"):
        config.with_overrides(dt=0.003)


def test_output_dir_resolves_against_the_config_like_the_robot(tmp_path):
    folder = tmp_path / "experiments"
    folder.mkdir()
    (folder / "exp.toml").write_text('[robot]\nsource = "two_link"\n[output]\ndir = "out/here"\n')
    assert load_config(folder / "exp.toml").output_dir() == folder / "out" / "here"
    (folder / "abs.toml").write_text(f'[robot]\nsource = "two_link"\n[output]\ndir = "{tmp_path / "abs"}"\n')
    assert load_config(folder / "abs.toml").output_dir() == tmp_path / "abs"
    # A command-line override is a path of the caller's working folder, not of the config.
    assert load_config(folder / "exp.toml").with_overrides(out="cli").output_dir() == Path("cli")
    # Without [output] dir: results/run/<config name> under the working folder.
    (folder / "none.toml").write_text('[robot]\nsource = "two_link"\n')
    assert load_config(folder / "none.toml").output_dir() == Path("results") / "run" / "none"
    # One rule for every command (docs/conventions.md): results/<command>/<config>, or <dir>/<command>.
    assert load_config(folder / "none.toml").output_dir("compare") == Path("results") / "compare" / "none"
    assert load_config(folder / "exp.toml").output_dir("dryrun") == folder / "out" / "here" / "dryrun"
