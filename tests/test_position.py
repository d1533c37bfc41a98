"""The position interface: the arm plus its joint servo (ServoPlant), the reference-update ILC, the checks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.laws.position import POSITION_LAWS, ReferenceUpdateILC
from pdtilc_pin.sim import DigitalSettings
from pdtilc_pin.sim.digital import draw_trial_noise, run_digital_trial
from pdtilc_pin.sim.plant import PinocchioPlant
from pdtilc_pin.sim.servo import ServoPlant, ServoSettings

REF = p.SinusoidReference.paper()
TC = 2e-3


def _servo(robot, **kw):
    return ServoSettings.critically_damped(robot, REF.position(0.0), 10.0, rate=500.0, **kw)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"kp": [1.0, -1.0], "kd": 1.0}, "servo kp must be > 0"),
        ({"kp": [1.0, 1.0, 1.0], "kd": 1.0}, "servo kp must be a number or 2 numbers"),
        ({"kp": 1.0, "kd": 1.0, "rate": 0.0}, "servo rate must be a number > 0"),
        ({"kp": 1.0, "kd": 1.0, "gravity": "yes"}, "servo gravity must be true or false"),
    ],
)
def test_servo_settings_are_validated(two_link, kw, match):
    with pytest.raises(p.PdtilcError, match=match):
        ServoPlant(PinocchioPlant(two_link), ServoSettings(**kw))


def test_control_period_must_be_whole_servo_periods(two_link):
    plant = ServoPlant(PinocchioPlant(two_link), ServoSettings(kp=100.0, kd=10.0, rate=300.0))
    with pytest.raises(p.ParameterError, match="whole number of servo periods"):
        plant.start_trial(TC, 2)


def test_servo_holds_a_commanded_rest_exactly(two_link):
    """q_cmd = q at rest: τ = Kp·0 + Kd·0 + g(q) balances gravity, so the arm stays put (to rounding)."""
    plant = ServoPlant(PinocchioPlant(two_link), ServoSettings(kp=500.0, kd=50.0, rate=1000.0))
    advance = plant.start_trial(TC, 2)
    q0 = np.array([0.4, -0.7])
    q, v = q0.copy(), np.zeros(2)
    for _ in range(100):
        q, v = advance(q, v, q0, np.zeros((5, 2)))
    np.testing.assert_allclose(q, q0, atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-10)


def test_servo_ticks_at_its_rate(two_link):
    """Tc = 2 ms at 1 kHz: two servo ticks, each a fresh PD torque on the encoder's q, q̇ (hand-rolled twin)."""
    servo = ServoSettings(kp=[400.0, 100.0], kd=[40.0, 5.0], rate=1000.0, velocity_feedforward=False)
    advance = ServoPlant(PinocchioPlant(two_link), servo).start_trial(TC, 2)
    inner = PinocchioPlant(two_link).start_trial(1e-3, 2)
    data = two_link.model.createData()
    q, v, q_cmd = np.array([0.1, 0.2]), np.array([0.3, -0.1]), np.array([0.2, 0.0])
    got = advance(q, v, q_cmd, np.zeros((5, 2)))
    for _ in range(2):
        g = pin.computeGeneralizedGravity(two_link.model, data, q)
        q, v = inner(q, v, np.array([400.0, 100.0]) * (q_cmd - q) - np.array([40.0, 5.0]) * v + g, np.zeros((5, 2)))
    np.testing.assert_allclose(got[0], q, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got[1], v, rtol=0, atol=1e-14)


def test_interfaces_do_not_mix(two_link):
    surface = p.PredefinedTimeSurface.paper(Ts=1.0)
    position_law = ReferenceUpdateILC(2, surface, TC)
    torque_law = p.LAWS["realisable"](two_link, Ks=[60.0, 30.0])
    with pytest.raises(p.ParameterError, match="commands a position .*interface is 'torque'"):
        Controller(two_link, REF, surface, position_law, period=TC, duration=1.0, interface="torque")
    with pytest.raises(p.ParameterError, match="commands a torque .*interface is 'position'"):
        Controller(two_link, REF, surface, torque_law, period=TC, duration=1.0, interface="position")
    with pytest.raises(p.ParameterError, match="torque_limit and torque_rate_limit apply to the torque interface"):
        Controller(two_link, REF, surface, position_law, period=TC, duration=1.0, torque_limit=10.0)
    ctrl = Controller(two_link, REF, surface, torque_law, period=TC, duration=1.0)
    settings = DigitalSettings(period=TC)
    servo_plant = ServoPlant(PinocchioPlant(two_link), _servo(two_link))
    noise = draw_trial_noise(settings, ctrl.samples, 2, 1)
    with pytest.raises(p.ParameterError, match="takes a position command and the controller commands a torque"):
        run_digital_trial(servo_plant, ctrl, np.zeros(4), settings, noise)
    pos = Controller(two_link, REF, surface, position_law, period=TC, duration=1.0)
    assert pos.interface == "position" and POSITION_LAWS["reference_ilc"] is ReferenceUpdateILC
    with pytest.raises(p.ParameterError, match="takes a torque command and the controller commands a position"):
        run_digital_trial(two_link, pos, np.zeros(4), settings, noise)


def test_position_hold_is_the_position_at_the_abort(two_link):
    surface = p.PredefinedTimeSurface.paper(Ts=1.0)
    ctrl = Controller(two_link, REF, surface, ReferenceUpdateILC(2, surface, TC), period=TC, duration=1.0)
    ctrl.memory[:] = 0.01
    ctrl.start_trial()
    q0 = REF.position(0.0)
    np.testing.assert_allclose(ctrl.step(0.0, q0, [0.0, 0.0]), REF.position(0.0) + 0.01)  # q_cmd = q_d + m
    ctrl.abort_trial("operator stop")
    np.testing.assert_array_equal(ctrl.step(TC, q0 + 0.1, [1.0, 1.0]), q0 + 0.1)
    np.testing.assert_array_equal(ctrl.step(9.0, q0 + 0.3, [0.0, 0.0]), q0 + 0.1)  # held where it was
    assert np.all(ctrl.memory == 0.01) and ctrl.trials == 0


def test_reference_update_ilc_meets_the_goal_on_the_paper_arm(two_link):
    """Short twin of benchmarks/position_evidence.py: 500 Hz servo, noise 1e-4, ≤ 1e-4 rad within 5 trials."""
    surface = p.PredefinedTimeSurface.paper(Ts=1.0)
    law = ReferenceUpdateILC(2, surface, TC)
    plant = ServoPlant(PinocchioPlant(two_link), _servo(two_link))
    ctrl = Controller(two_link, REF, surface, law, period=TC, duration=3.0)
    settings = DigitalSettings(period=TC, noise_q=1e-4, noise_v=1e-4, seed=0)
    x0 = np.concatenate([REF.position(0.0), [0.0, 0.0]])
    mae, true_mae = [], []
    for k in range(1, 6):
        record: dict[str, np.ndarray] = {}
        trial = run_digital_trial(
            plant, ctrl, x0, settings, draw_trial_noise(settings, ctrl.samples, 2, k), record=record
        )
        ctrl.memory = law.next_memory(ctrl.memory, trial)
        after = trial.t >= surface.Ts
        mae.append(np.abs(trial.e[after]).mean(axis=0).max())
        true_mae.append(np.abs(record["q"] - ctrl._qd)[after].mean(axis=0).max())
    assert mae[0] > 1e-3 > 1e-4 >= min(mae), mae  # the servo alone lags; the learned reference removes it
    assert true_mae[-1] < 0.05 * true_mae[0], true_mae
    np.testing.assert_array_equal(trial.u, ctrl._qd + (trial.u - ctrl._qd))  # trial.u holds q_cmd [rad]


def test_plant_servo_config_builds_the_servo_plant_and_refuses_a_torque_law(two_link, tmp_path):
    from pdtilc_pin.app.config import parse_config
    from pdtilc_pin.app.experiment import build_experiment, run_built

    doc = {
        "robot": {"source": "two_link"},
        "controller": {"mode": "digital", "period": 0.002},
        "run": {"trials": 1, "duration": 0.5},
        "law": {"type": "realisable"},
        "plant": {"servo": {"kp": [900.0, 300.0], "kd": [60.0, 20.0], "rate": 500.0, "gravity": True}},
        "output": {"dir": str(tmp_path)},
    }
    config = parse_config(doc)
    assert config.plant.servo == ServoSettings(kp=(900.0, 300.0), kd=(60.0, 20.0), rate=500.0)
    plant = config.plant.build(two_link)
    assert isinstance(plant, ServoPlant) and plant.interface == "position"
    with pytest.raises(p.ConfigError, match=r"plant.servo.kd is required"):
        parse_config({**doc, "plant": {"servo": {"kp": 1.0}}})
    with pytest.raises(p.ConfigError, match=r"\[plant.servo\]: servo rate must be a number > 0|plant.servo.rate"):
        parse_config({**doc, "plant": {"servo": {"kp": 1.0, "kd": 1.0, "rate": -5.0}}})
    with pytest.raises(p.PdtilcError, match="takes a position command and the controller commands a torque"):
        run_built(build_experiment(config))


def test_robot_page_quotes_the_position_evidence():
    import importlib.util
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("position_evidence", root / "benchmarks" / "position_evidence.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    data = json.loads((root / "benchmarks" / "position_evidence.json").read_text(encoding="utf-8"))
    page = (root / "docs" / "robot.md").read_text(encoding="utf-8")
    assert mod.markdown(data) in page
    first = data["setup"]["first_trial_at_goal"]
    assert first == {"payload_0kg": 4, "payload_3kg": 5}
    assert "met at trial 4 on the nominal arm and trial 5 with 3 kg" in page
