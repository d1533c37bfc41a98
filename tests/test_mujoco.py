"""The MuJoCo plant: the same dynamics as Pinocchio's, the same trials, friction the controller never sees.

Marked ``mujoco`` and skipped where the ``mujoco`` extra is not installed, except the tests at the
end, which check what a user without it gets.
"""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.exceptions import ConfigError, DivergenceError, MissingDependencyError, ParameterError
from pdtilc_pin.laws import LAWS, LawContext, law_from_params
from pdtilc_pin.sim import DigitalSettings, PlantSettings, TimeGrid, plant_robot, simulate_trial


def _mujoco():
    return pytest.importorskip("mujoco")


def _pin_dynamics(robot: p.Robot, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = pin.crba(robot.model, robot.data, q)
    return np.triu(m) + np.triu(m, 1).T, np.array(pin.nonLinearEffects(robot.model, robot.data, q, v))


def _mj_plant(robot: p.Robot, **kw):
    _mujoco()
    return PlantSettings(engine="mujoco", **kw).build(robot)


@pytest.mark.mujoco
@pytest.mark.parametrize("name", ["two_link", "ur5", "panda"])
@pytest.mark.parametrize("change", [{}, {"payload": 0.7, "mass_scale": 1.3}])
def test_mass_matrix_and_bias_forces_equal_pinocchio(name, change, request):
    robot = request.getfixturevalue(name)
    plant = _mj_plant(robot, **change)
    model = plant_robot(robot, **change)
    rng = np.random.default_rng(19)
    for _ in range(10):
        q, v = rng.uniform(-3.0, 3.0, robot.nv), rng.uniform(-3.0, 3.0, robot.nv)
        m_mj, h_mj = plant.dynamics(q, v)  # mj_fullM, qfrc_bias
        m_pin, h_pin = _pin_dynamics(model, q, v)  # crba, nonLinearEffects
        np.testing.assert_allclose(m_mj, m_pin, rtol=0, atol=1e-10)
        np.testing.assert_allclose(h_mj, h_pin, rtol=0, atol=1e-10)
    assert plant.total_mass == pytest.approx(model.total_mass, rel=1e-12)


@pytest.mark.mujoco
def test_a_joint_locked_away_from_zero_is_fixed_where_pinocchio_locked_it():
    robot = p.load_robot("ur5", locked_joints={"elbow_joint": 0.9, "wrist_3_joint": -0.4})
    plant = _mj_plant(robot)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = rng.uniform(-2.0, 2.0, robot.nv), rng.uniform(-2.0, 2.0, robot.nv)
        m_mj, h_mj = plant.dynamics(q, v)
        m_pin, h_pin = _pin_dynamics(robot, q, v)
        np.testing.assert_allclose(m_mj, m_pin, rtol=0, atol=1e-10)
        np.testing.assert_allclose(h_mj, h_pin, rtol=0, atol=1e-10)


@pytest.mark.mujoco
def test_armature_adds_to_the_diagonal_of_the_plant_only(two_link):
    plant = _mj_plant(two_link, armature=(0.2, 0.05))
    q, v = np.array([0.4, -1.1]), np.array([0.3, 0.2])
    m_mj, _ = plant.dynamics(q, v)
    np.testing.assert_allclose(m_mj, _pin_dynamics(two_link, q, v)[0] + np.diag([0.2, 0.05]), atol=1e-10)
    assert np.all(np.asarray(two_link.model.armature) == 0.0)  # the controller's model is untouched


def _trial(robot, law, plant, *, substeps=2, duration=1.0):
    ref = (
        p.SinusoidReference.paper()
        if robot.nv == 2
        else p.SinusoidReference(
            amplitude=np.full(robot.nv, 0.2),
            omega=np.full(robot.nv, 1.0),
            phase=np.zeros(robot.nv),
            offset=np.zeros(robot.nv),
        )
    )
    x0 = np.concatenate([ref.position(0.0) + 0.05, np.zeros(robot.nv)])
    return simulate_trial(
        robot,
        ref,
        p.PredefinedTimeSurface(Ts=0.5),
        law,
        x0,
        None,
        TimeGrid(duration, 1e-3),
        digital=DigitalSettings(period=1e-3, substeps=substeps),
        plant=plant,
        engine="python",
    )


@pytest.mark.mujoco
@pytest.mark.parametrize("name", list(LAWS))
def test_every_law_runs_on_mujoco_as_on_the_pinocchio_plant(two_link, name):
    # MuJoCo's RK4 with timestep Tc/substeps and no friction is the Pinocchio plant's RK4 to rounding
    # (measured by benchmarks/mujoco_agreement.py: docs/mujoco.md).
    law = law_from_params(name, {}, LawContext(two_link, np.array([[0.0, 1.0], [1.0, 0.0]]), dt=1e-3))
    plant = _mj_plant(two_link)
    try:
        ours = _trial(two_link, law, None)
    except DivergenceError as err:  # the stability check refuses the law before the trial: on MuJoCo too
        with pytest.raises(DivergenceError) as again:
            _trial(two_link, law, plant)
        assert str(again.value) == str(err)
        return
    theirs = _trial(two_link, law, plant)
    assert np.abs(theirs.q - ours.q).max() < 1e-9
    assert np.abs(theirs.v - ours.v).max() < 1e-7


@pytest.mark.mujoco
def test_a_first_order_integrator_differs_by_its_truncation_error(two_link):
    law = law_from_params("pd", {}, LawContext(two_link, np.array([[0.0, 1.0], [1.0, 0.0]]), dt=1e-3))
    ours = _trial(two_link, law, None)
    coarse = np.abs(_trial(two_link, law, _mj_plant(two_link, integrator="Euler"), substeps=2).q - ours.q).max()
    fine = np.abs(_trial(two_link, law, _mj_plant(two_link, integrator="Euler"), substeps=8).q - ours.q).max()
    assert 1e-6 < coarse < 1e-2  # measured 7.0e-4 rad over 2 s (semi-implicit Euler, h = 0.5 ms)
    assert fine < 0.4 * coarse  # first order: 4× smaller steps, about 4× smaller error


@pytest.mark.mujoco
def test_coulomb_friction_holds_a_torque_below_it_and_damping_dissipates():
    robot = p.load_robot("two_link", gravity=(0.0, 0.0, 0.0))
    moved = {}
    for friction in (1.0, 0.0):
        step = _mj_plant(robot, friction=friction).start_trial(1e-3, 2)
        q, v = np.zeros(2), np.zeros(2)
        for _ in range(500):  # 0.5 s under ±0.5 N·m, half the friction
            q, v = step(q, v, np.array([0.5, -0.5]), np.zeros((5, 2)))
        moved[friction] = np.abs(q)
    # MuJoCo's friction loss is a soft constraint: it creeps (measured 8.3e-4 rad), 280× less than the free arm.
    assert np.all(moved[1.0] < 0.01 * moved[0.0]) and moved[0.0].min() > 1e-2
    damped = _mj_plant(robot, damping=0.5)
    step = damped.start_trial(1e-3, 2)
    q, v = np.array([0.2, 0.5]), np.array([2.0, -1.0])
    energy, power = [0.5 * v @ damped.dynamics(q, v)[0] @ v], [0.5 * v @ v]
    for _ in range(300):  # no torque, no gravity: dE/dt = −b·|q̇|², E = ½·q̇ᵀ·M(q)·q̇
        q, v = step(q, v, np.zeros(2), np.zeros((5, 2)))
        energy.append(0.5 * v @ damped.dynamics(q, v)[0] @ v)
        power.append(0.5 * v @ v)
    assert np.all(np.diff(energy) < 0)
    dissipated = float(np.trapezoid(power, dx=1e-3))  # b·∫|q̇|² dt = ∫ ½·|q̇|² dt with b = 0.5
    assert energy[0] - energy[-1] == pytest.approx(dissipated, rel=1e-3)


def _doc(**plant) -> dict:
    return {
        "robot": {"source": "two_link"},
        "run": {"trials": 2, "duration": 0.6, "seed": 1},
        "surface": {"Ts": 0.3},
        "law": {"type": "realisable"},
        "controller": {"mode": "digital"},
        "plant": plant,
    }


@pytest.mark.mujoco
def test_a_config_runs_on_mujoco_and_the_controller_never_sees_the_friction():
    _mujoco()
    config = parse_config(_doc(engine="mujoco", friction=[1.0, 0.5], damping=0.5, payload=0.3))
    assert (config.plant.engine, config.plant.friction, config.payload) == ("mujoco", (1.0, 0.5), 0.3)
    exp, result = run_experiment(config, progress=None)
    assert exp.plant is not None and exp.plant.name == "two_link (MuJoCo)"
    assert result.meta["plant"] == "two_link (MuJoCo)" and len(result) == 2
    np.testing.assert_array_equal(np.asarray(exp.robot.model.armature), 0.0)
    _, frictionless = run_experiment(parse_config(_doc(engine="mujoco", payload=0.3)), progress=None)
    assert not np.allclose(result.trials[0].u, frictionless.trials[0].u)  # the friction acts on the plant


@pytest.mark.mujoco
def test_robustness_runs_the_mujoco_scenarios():
    _mujoco()
    from pdtilc_pin.app.robustness import SCENARIOS, run_robustness

    chosen = tuple(s for s in SCENARIOS if s.name.startswith("MuJoCo"))
    assert [s.name for s in chosen] == ["MuJoCo plant", "MuJoCo + friction 1 N·m + damping 0.5"]
    config = parse_config({k: v for k, v in _doc().items() if k not in ("plant", "controller")})
    rows = run_robustness(config, laws=("realisable",), scenarios=chosen, ablations=False)
    assert [r.scenario for r in rows] == [s.name for s in chosen]
    assert all(r.diverged_at_trial is None and np.isfinite(r.final_error) for r in rows)


@pytest.mark.mujoco
def test_compare_runs_on_mujoco():
    _mujoco()
    from pdtilc_pin.app.compare import compare_laws

    config = parse_config(_doc(engine="mujoco")).with_overrides(duration=2.5)  # longer than the 2 s transient
    comparison = compare_laws(config, ["realisable", "pd"], progress=False, ablations=False)
    assert [o.law for o in comparison.outcomes] == ["realisable", "pd"]
    assert all(o.diverged is None for o in comparison.outcomes)


def test_engine_mujoco_without_mujoco_is_an_error_naming_the_extra(two_link, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # what `import mujoco` gives where it is not installed
    monkeypatch.delitem(sys.modules, "pdtilc_pin.sim.mujoco_plant", raising=False)
    with pytest.raises(MissingDependencyError, match=r'pip install "pdtilc_pin\[mujoco\]"'):
        PlantSettings(engine="mujoco").build(two_link)
    config = parse_config(_doc(engine="mujoco"))  # the config itself is valid
    with pytest.raises(MissingDependencyError, match="mujoco"):
        build_experiment(config)


def test_the_core_imports_without_mujoco(monkeypatch):
    import subprocess

    code = (
        "import sys; sys.modules['mujoco'] = None; import pdtilc_pin, pdtilc_pin.sim, pdtilc_pin.app.cli; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"


@pytest.mark.parametrize(
    "plant, message",
    [
        ({"armature": 0.1}, "plant armature needs engine = 'mujoco'"),
        ({"engine": "bullet"}, "plant.engine must be one of 'pinocchio', 'mujoco'"),
        ({"engine": "mujoco", "damping": -1.0}, "plant.damping must be >= 0"),
        ({"engine": "mujoco", "integrator": "leapfrog"}, "plant.integrator must be one of"),
    ],
)
def test_bad_plant_keys_are_config_errors(plant, message):
    with pytest.raises(ConfigError, match=message):
        parse_config(_doc(**plant))


def test_plant_settings_check_themselves():
    with pytest.raises(ParameterError, match="engine must be one of"):
        PlantSettings(engine="ode")
    assert PlantSettings().changes_model is False and PlantSettings(payload=1.0).changes_model is True


@pytest.mark.mujoco
def test_a_users_mjcf_is_matched_to_the_urdf_by_joint_name(ur5, tmp_path):
    mujoco = _mujoco()
    from pdtilc_pin.sim.mujoco_plant import mujoco_model_from_urdf

    mjcf = tmp_path / "ur5.xml"
    mujoco.mj_saveLastXML(str(mjcf), mujoco_model_from_urdf(ur5))  # an MJCF of the same arm
    plant = _mj_plant(ur5, model=str(mjcf), payload=0.5)
    q, v = np.linspace(-1.0, 1.0, 6), np.linspace(0.5, -0.5, 6)
    m_mj, h_mj = plant.dynamics(q, v)
    m_pin, h_pin = _pin_dynamics(plant_robot(ur5, payload=0.5), q, v)
    # The saved MJCF writes its numbers with 6 significant digits: agreement to that.
    np.testing.assert_allclose(m_mj, m_pin, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(h_mj, h_pin, rtol=1e-4, atol=1e-5)
    renamed = mjcf.read_text().replace('name="elbow_joint"', 'name="elbow"')
    (tmp_path / "renamed.xml").write_text(renamed)
    with pytest.raises(p.UnknownJointError, match="no joint 'elbow_joint'.*'elbow'"):
        _mj_plant(ur5, model=str(tmp_path / "renamed.xml"))


def test_docs_quote_the_measured_agreement():
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    data = json.loads((root / "docs" / "mujoco" / "agreement.json").read_text(encoding="utf-8"))
    text = (root / "docs" / "mujoco.md").read_text(encoding="utf-8")
    for figures in data["dynamics"].values():
        assert f"{figures['max_abs_dM']:.1e}" in text and f"{figures['max_abs_dh']:.1e}" in text
    for per_law in data["trials_two_link_2s"].values():
        rows = [v for v in per_law.values() if isinstance(v, dict)]
        assert f"{max(r['max_abs_dq'] for r in rows):.1e}" in text
        assert f"{max(r['max_abs_du'] for r in rows):.1e}" in text


@pytest.mark.mujoco
def test_a_sweep_takes_the_plant_as_an_axis():
    _mujoco()
    from pdtilc_pin.app.sweep import parse_sweep
    from pdtilc_pin.app.sweep_run import _task, execute_run

    doc = {"base": _doc(), "seeds": 1, "axes": {"plant.engine": ["pinocchio", "mujoco"], "plant.payload": [0.2]}}
    spec = parse_sweep(doc)
    assert sorted(r.params["plant.engine"] for r in spec.runs) == ["mujoco", "pinocchio"]
    records = {r.params["plant.engine"]: execute_run(_task(spec, r)) for r in spec.runs}
    assert {k: v.status for k, v in records.items()} == {"mujoco": "ok", "pinocchio": "ok"}
    assert records["mujoco"].key != records["pinocchio"].key
