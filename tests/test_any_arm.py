"""Any URDF arm learns with the defaults: UR5, Panda, the 3-DOF example; the defaults themselves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.app.config import load_config, parse_config
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.laws.paper import default_gains
from pdtilc_pin.references.sinusoid import default_reference
from pdtilc_pin.robot import joint_ranges

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _assert_learns(result):
    mae = result.mae_after_ts
    # The worst joint's mean |e| after Ts drops two orders of magnitude from trial 1 to trial 3
    # (a joint already at the integrator's floor in trial 1 cannot drop further).
    assert mae[2].max() <= mae[0].max() / 100, mae
    assert mae[-1].max() < 1e-4, mae
    assert np.all(result.rho_max < 1.0)


@pytest.mark.parametrize("name", ["ur5", "panda"])
@pytest.mark.parametrize("seed", [0, 1])
def test_example_robot_data_arm_learns_with_defaults(name, seed):
    """A config naming only the robot (short horizon: T = 6 s, Ts = 2.4 s)."""
    config = parse_config({"robot": {"source": name}, "run": {"trials": 3, "duration": 6.0, "seed": seed}})
    exp, result = run_experiment(config, progress=None)
    assert exp.robot.nv == {"ur5": 6, "panda": 7}[name]
    _assert_learns(result)


def test_three_dof_example_learns():
    config = load_config(EXAMPLES / "three_dof.toml").with_overrides(trials=3, duration=6.0)
    exp, result = run_experiment(config, progress=None)
    assert exp.robot.joint_names == ["base_yaw", "shoulder_pitch", "elbow_pitch"]
    assert exp.robot.total_mass == pytest.approx(9.0)
    _assert_learns(result)


@pytest.mark.parametrize("name", ["two_link", "ur5", "panda", "kinova", "xarm7", "z1"])
def test_default_reference_stays_inside_limits_and_speeds(name):
    robot = p.load_robot(name)
    ref = default_reference(robot)
    lower, upper, _ = joint_ranges(robot)
    qd, vd, _ = ref.sample(np.linspace(0, 60, 6001))
    assert np.all(qd >= lower - 1e-12) and np.all(qd <= upper + 1e-12)
    vel = np.where(np.isfinite(robot.velocity_limits), robot.velocity_limits, np.inf)
    assert np.all(np.abs(vd) <= 0.25 * vel + 1e-12)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_default_gains_hold_theorem_3_with_margin(name):
    robot = p.load_robot(name)
    exp = build_experiment(parse_config({"robot": {"source": name}}))
    rng = np.random.default_rng(2)
    lower, upper, _ = joint_ranges(robot)
    ref = exp.reference
    for t in rng.uniform(0, 10, 50):
        rho = exp.law.rho(robot.inverse_mass_matrix(ref.position(t)))
        assert rho <= 1 / (2 * 25 - 1) + 1e-9
    # Margin is a real knob: a smaller one gives a larger ρ.
    law = default_gains(robot, np.array([ref.position(0.0)]), margin=2.0)
    assert law.rho(robot.inverse_mass_matrix(ref.position(0.0))) == pytest.approx(1 / 3, rel=1e-6)


def test_default_initial_states_are_scaled_to_limits():
    robot = p.load_robot("panda")
    exp = build_experiment(parse_config({"robot": {"source": "panda"}, "run": {"trials": 50}}))
    lower, upper, span = joint_ranges(robot)
    q0, v0 = exp.initial_states[:, :7], exp.initial_states[:, 7:]
    assert np.all(q0 >= lower) and np.all(q0 <= upper)
    assert np.all(np.abs(q0 - exp.reference.position(0.0)) <= 0.1 * span / 2 + 1e-12)
    assert np.all(np.abs(v0) <= 0.1 * robot.velocity_limits + 1e-12)
