# ruff: noqa: N802  (the fakes keep the SDKs' method names)
"""The SDK-shaped adapters of examples/adapters/ run the real Controller against fakes of the SDKs.

The fakes keep the SDKs' names, argument lists and call order (and refuse the wrong order), and
drive a simulated arm one control period per command."""

from __future__ import annotations

import importlib.util
import types
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.laws import LawContext, law_from_params
from pdtilc_pin.laws.position import ReferenceUpdateILC
from pdtilc_pin.sim.plant import PinocchioPlant, plant_robot
from pdtilc_pin.sim.servo import ServoPlant, ServoSettings

ADAPTERS = Path(__file__).resolve().parents[1] / "examples" / "adapters"
REF = p.SinusoidReference.paper()
SURFACE = p.PredefinedTimeSurface.paper(Ts=0.5)


def _adapter(name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(name, ADAPTERS / f"{name}.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _torque_ctrl(robot, period=1e-3):
    law = law_from_params("realisable", {}, LawContext(robot, np.atleast_2d(REF.position(0.0)), dt=period))
    return Controller(robot, REF, SURFACE, law, period=period, duration=1.5)


class SimArm:
    """The simulated arm behind a fake: a plant advanced one period per command, reset at rest."""

    def __init__(self, plant, period: float, n: int) -> None:
        self.plant, self.period, self.n = plant, period, n
        self.q, self.v = np.zeros(n), np.zeros(n)
        self.steps = 0
        self.restart()

    def restart(self) -> None:
        self.advance = self.plant.start_trial(self.period, 2)

    def move_to(self, q) -> None:
        self.q, self.v = np.array(q, dtype=float), np.zeros(self.n)
        self.restart()

    def apply(self, command) -> None:
        self.q, self.v = self.advance(self.q, self.v, np.asarray(command, dtype=float), np.zeros((5, self.n)))
        self.steps += 1


# -- pylibfranka ---------------------------------------------------------------------------
def fake_pylibfranka(arm: SimArm, gravity_model: p.Robot) -> tuple[types.ModuleType, object]:
    """A module with ``Torques`` and a robot whose ``start_torque_control()`` gives readOnce/writeOnce."""
    data = gravity_model.model.createData()

    class Torques:
        def __init__(self, tau_J: list[float]) -> None:
            if len(tau_J) != arm.n:
                raise ValueError(f"Torques needs {arm.n} values")
            self.tau_J, self.motion_finished = list(tau_J), False

    class RobotState:
        def __init__(self, q, dq) -> None:
            self.q, self.dq = list(q), list(dq)

    class Duration:
        def __init__(self, s: float) -> None:
            self.s = s

        def to_sec(self) -> float:
            return self.s

    class ActiveControl:
        def __init__(self) -> None:
            self.expect, self.finished = "read", False

        def readOnce(self):
            assert not self.finished and self.expect == "read", "readOnce out of order"
            self.expect = "write"
            return RobotState(arm.q, arm.v), Duration(arm.period)

        def writeOnce(self, torques: Torques) -> None:
            assert not self.finished and self.expect == "write", "writeOnce out of order"
            assert isinstance(torques, Torques)
            self.expect = "read"
            g = pin.computeGeneralizedGravity(gravity_model.model, data, arm.q)  # the robot adds gravity
            arm.apply(np.array(torques.tau_J) + g)
            self.finished = torques.motion_finished

    class Robot:
        def __init__(self) -> None:
            self.active: ActiveControl | None = None

        def start_torque_control(self) -> ActiveControl:
            assert self.active is None or self.active.finished, "a control loop is already running"
            arm.restart()
            self.active = ActiveControl()
            return self.active

    module = types.ModuleType("pylibfranka")
    module.Torques = Torques  # type: ignore[attr-defined]
    return module, Robot()


def test_franka_adapter_learns_through_the_fake(two_link):
    real = plant_robot(two_link, payload=1.0)  # a payload the controller's model does not know
    arm = SimArm(PinocchioPlant(real), 1e-3, 2)
    franka, robot = fake_pylibfranka(arm, real)
    ctrl = _torque_ctrl(two_link)
    lines: list[str] = []
    errors = _adapter("franka_torque").run_trials(
        franka, robot, ctrl, 3, move_to_start=lambda: arm.move_to(REF.position(0.0)), log=lines.append
    )
    assert len(errors) == 3 and errors[2] < 0.6 * errors[0] and errors[2] < 2e-4, errors  # the payload learned
    assert arm.steps == 3 * ctrl.samples and lines[0].startswith("trial 1: mean |e| after Ts")


# -- ur_rtde -------------------------------------------------------------------------------
class FakeRTDEControl:
    """RTDEControlInterface's shape: initPeriod/waitPeriod around one directTorque or servoJ per period."""

    def __init__(self, arm: SimArm, mode: str) -> None:
        self.arm, self.mode, self.clock, self.open = arm, mode, 0, None
        self.servoj_args: tuple | None = None

    def initPeriod(self) -> int:
        assert self.open is None, "initPeriod twice without waitPeriod"
        self.open = self.clock
        return self.clock

    def waitPeriod(self, t_cycle_start: int) -> None:
        assert self.open == t_cycle_start, "waitPeriod needs the initPeriod timestamp"
        self.open, self.clock = None, self.clock + 1

    def directTorque(self, torque: list[float], friction_comp: bool = True) -> bool:
        assert self.mode == "torque" and self.open is not None and len(torque) == self.arm.n
        self.arm.apply(torque)
        return True

    def servoJ(self, q, speed, acceleration, time, lookahead_time, gain) -> bool:
        assert self.mode == "position" and self.open is not None and len(q) == self.arm.n
        assert abs(time - self.arm.period) < 1e-12 and 0.03 <= lookahead_time <= 0.2 and 100 <= gain <= 2000
        self.arm.apply(q)
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        return True

    def moveJ(self, q, speed: float = 1.05, acceleration: float = 1.4, asynchronous: bool = False) -> bool:
        self.arm.move_to(q)
        return True


class FakeRTDEReceive:
    def __init__(self, arm: SimArm) -> None:
        self.arm = arm

    def getActualQ(self) -> list[float]:
        return self.arm.q.tolist()

    def getActualQd(self) -> list[float]:
        return self.arm.v.tolist()


def test_ur_rtde_adapter_direct_torque(two_link):
    arm = SimArm(PinocchioPlant(plant_robot(two_link, payload=1.0)), 2e-3, 2)
    ctrl = _torque_ctrl(two_link, period=2e-3)
    run = _adapter("ur_rtde_loop").run_trials
    errors = run(FakeRTDEControl(arm, "torque"), FakeRTDEReceive(arm), ctrl, 3, log=lambda s: None)
    assert len(errors) == 3 and errors[2] < 0.6 * errors[0] and errors[2] < 2e-4, errors  # the payload learned


def test_ur_rtde_adapter_servoj_learns_the_position_correction(two_link):
    servo = ServoSettings.critically_damped(two_link, REF.position(0.0), 10.0, rate=500.0)
    arm = SimArm(ServoPlant(PinocchioPlant(two_link), servo), 2e-3, 2)
    law = ReferenceUpdateILC(2, SURFACE, 2e-3)
    ctrl = Controller(two_link, REF, SURFACE, law, period=2e-3, duration=1.5)
    run = _adapter("ur_rtde_loop").run_trials
    errors = run(FakeRTDEControl(arm, "position"), FakeRTDEReceive(arm), ctrl, 4, log=lambda s: None)
    assert len(errors) == 4 and errors[3] < 0.1 * errors[0], errors


# -- MuJoCo --------------------------------------------------------------------------------
def test_mujoco_loop_adapter(two_link):
    mujoco = pytest.importorskip("mujoco")
    from pdtilc_pin.sim.mujoco_plant import MuJoCoPlant

    plant = MuJoCoPlant.from_robot(two_link)
    plant.model.opt.timestep = 5e-4
    ctrl = _torque_ctrl(two_link)
    errors = _adapter("mujoco_loop").run_trials(
        mujoco, plant.model, ctrl, 3, qpos=plant.qpos, dof=plant.dof, log=lambda s: None
    )
    assert len(errors) == 3 and errors[2] < 1e-3, errors
