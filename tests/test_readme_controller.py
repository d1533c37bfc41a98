"""The README's controller example runs as written against a simulated UR5 (the robot's SDK faked)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

import pdtilc_pin as p
from pdtilc_pin.sim.plant import PinocchioPlant, plant_robot

README = Path(__file__).resolve().parents[1] / "README.md"


def controller_block() -> str:
    """The README's python block that runs the Controller's loop."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)
    (block,) = [b for b in blocks if "ctrl.end_trial()" in b]
    return block


class SimulatedRobot:
    """read_state / send_torque of a robot SDK, on the Pinocchio plant; back at rest at q(0) after every trial."""

    def __init__(self, robot: p.Robot, q0: np.ndarray, period: float, samples: int) -> None:
        self.advance = PinocchioPlant(robot).start_trial(period, 2)
        self.q0, self.samples, self.k = np.array(q0, dtype=float), samples, 0
        self.q, self.v = self.q0.copy(), np.zeros_like(self.q0)
        self.d = np.zeros((5, len(q0)))

    def read_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.v.copy()

    def send_torque(self, tau: np.ndarray) -> None:
        self.k += 1
        if self.k == self.samples:  # the trial's last command: the robot is brought back to q_d(0)
            self.k, self.q, self.v = 0, self.q0.copy(), np.zeros_like(self.q0)
        else:
            self.q, self.v = self.advance(self.q, self.v, np.asarray(tau, dtype=float), self.d)


def test_readme_controller_example_runs_as_written(tmp_path, monkeypatch, capsys, ur5):
    block = controller_block()
    assert "if memory.exists():" in block  # the restore is guarded: the first run has no file
    # Shorter here than on the robot: 3 trials of 6 s instead of 30 of 10 s; and no abort on late steps,
    # since this machine is shared (the watchdog has its own tests in test_controller_safety.py).
    edits = {"range(30)": "range(3)", "duration=10.0": "duration=6.0", "max_overruns=10": "max_overruns=None"}
    short = block
    for old, new in edits.items():
        assert block.count(old) == 1, old
        short = short.replace(old, new)
    reference = p.SinusoidReference(amplitude=[0.3] * 6, omega=[1.0] * 6, offset=0.2)
    # The robot carries a 3 kg payload the controller's model does not know, and starts 0.02 rad off.
    fake = SimulatedRobot(plant_robot(ur5, payload=3.0), reference.position(0.0) + 0.02, 1e-3, 6001)
    monkeypatch.chdir(tmp_path)
    exec(compile(short, "README.md", "exec"), {"read_state": fake.read_state, "send_torque": fake.send_torque})
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["trial 1", "trial 2", "trial 3"]
    errors = [float(re.search(r"= (\S+) rad", line).group(1)) for line in lines]
    assert errors[1] < 0.1 * errors[0] and errors[2] < 1e-3, errors
    assert (tmp_path / "memory.npz").is_file()
    # A second run of the program restores the memory and goes on from trial 4.
    exec(compile(short, "README.md", "exec"), {"read_state": fake.read_state, "send_torque": fake.send_torque})
    assert capsys.readouterr().out.splitlines()[0].startswith("trial 4:")


def test_robot_page_table_is_the_logged_example():
    import importlib.util
    import json

    root = README.parent
    spec = importlib.util.spec_from_file_location("robot_example", root / "benchmarks" / "robot_example.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    data = json.loads((root / "benchmarks" / "robot_example.json").read_text(encoding="utf-8"))
    table = mod.markdown(data)
    assert table in (root / "docs" / "robot.md").read_text(encoding="utf-8"), table
    mae = [r["mae_after_ts_rad"] for r in data["trials"]]
    assert mae[1] < 0.05 * mae[0] and max(mae[1:]) < 1e-4  # the page's claims: one trial, then the floor
