"""TrialSetup: one object for what a trial needs; the step decided in one place."""

from __future__ import annotations

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.sim import DigitalSettings, PlantSettings, TimeGrid, TrialSetup, run_trial, simulate_trial, trial_step
from pdtilc_pin.sim.plant import FRICTION_WIDTH, PinocchioPlant


def _args():
    return p.SinusoidReference.paper(), p.PredefinedTimeSurface(Ts=0.5)


def test_the_step_is_the_period_in_digital_mode_else_dt(two_link):
    digital = DigitalSettings(period=2e-3)
    assert trial_step(1e-3, None) == 1e-3 and trial_step(1e-3, digital) == 2e-3
    ideal = TrialSetup.build(two_link, *_args(), duration=1.0, dt=5e-4)
    sampled = TrialSetup.build(two_link, *_args(), duration=1.0, dt=5e-4, digital=digital)
    assert (ideal.grid.dt, ideal.mode) == (5e-4, "ideal") and (sampled.grid.dt, sampled.mode) == (2e-3, "digital")


def test_run_trial_is_simulate_trial(two_link):
    law = p.PDTypeILC.paper()
    x0 = np.array([0.2, -0.1, 0.0, 0.3])
    setup = TrialSetup(two_link, *_args(), TimeGrid(1.0, 1e-3), engine="python")
    a = run_trial(setup, law, x0, None)
    b = simulate_trial(two_link, *_args(), law, x0, None, TimeGrid(1.0, 1e-3), engine="python")
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.u, b.u)


def test_a_setup_refuses_a_plant_it_cannot_use(two_link, ur5):
    grid = TimeGrid(1.0, 1e-3)
    heavier = PlantSettings(payload=1.0).build(two_link)
    with pytest.raises(p.ParameterError, match="digital mode only"):
        TrialSetup(two_link, *_args(), grid, plant=heavier)
    with pytest.raises(p.ShapeError, match="the plant has 6 joints; the controller's model has 2"):
        TrialSetup(two_link, *_args(), grid, digital=DigitalSettings(), plant=ur5)
    with pytest.raises(p.ParameterError, match="must equal the period"):
        TrialSetup(two_link, *_args(), TimeGrid(1.0, 5e-4), digital=DigitalSettings())
    assert TrialSetup(two_link, *_args(), grid, plant=two_link).plant is None  # the robot itself: no other plant


# -- the Pinocchio plant's joint friction (never seen by the controller's model) ---------------------------


def _rotor(inertia: float) -> p.Robot:
    """One revolute joint about z through its centre of mass: M = inertia [kg·m²], no gravity torque, h = 0."""
    import pinocchio as pin

    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "rotor")
    model.appendBodyToJoint(joint, pin.Inertia(1.0, np.zeros(3), np.diag([0.1, 0.1, inertia])), pin.SE3.Identity())
    return p.Robot(model=model, data=model.createData(), name="rotor", urdf_xml="")


def test_a_damped_joint_decays_as_the_closed_form():
    """I·q̈ = −D·q̇: q̇(t) = q̇0·e^(−D·t/I), q(t) = q0 + q̇0·I/D·(1 − e^(−D·t/I)); RK4 at h = 0.5 ms to 1e-10."""
    inertia, damping, v0 = 0.2, 0.5, 2.0
    plant = PinocchioPlant(_rotor(inertia), damping=np.array([damping]))
    step = plant.start_trial(1e-3, 2)
    q, v = np.zeros(1), np.array([v0])
    d = np.zeros((5, 1))
    for _ in range(1000):
        q, v = step(q, v, np.zeros(1), d)
    rate = damping / inertia
    assert abs(v[0] - v0 * np.exp(-rate)) < 1e-10 * v0
    assert abs(q[0] - v0 / rate * (1.0 - np.exp(-rate))) < 1e-10


def test_coulomb_friction_opposes_the_motion_by_its_smoothed_value():
    """Under a constant τ > F_c and q̇ ≫ w: I·q̈ = τ − F_c (tanh(q̇/w) = 1 to 1e-17), q̇ = q̇0 + (τ − F_c)·t/I."""
    inertia, coulomb, tau, v0 = 0.2, 1.0, 1.5, 1.0
    plant = PinocchioPlant(_rotor(inertia), friction=np.array([coulomb]))
    assert abs(plant.joint_friction(np.array([0.5 * FRICTION_WIDTH]))[0] - coulomb * np.tanh(0.5)) < 1e-15
    step = plant.start_trial(1e-3, 2)
    q, v = np.zeros(1), np.array([v0])
    for _ in range(500):
        q, v = step(q, v, np.array([tau]), np.zeros((5, 1)))
    a = (tau - coulomb) / inertia
    assert abs(v[0] - (v0 + a * 0.5)) < 1e-12
    assert abs(q[0] - (v0 * 0.5 + 0.5 * a * 0.25)) < 1e-12
    # Backwards the friction flips sign: it always opposes q̇.
    assert plant.joint_friction(np.array([-v0]))[0] == -plant.joint_friction(np.array([v0]))[0] < 0


def test_plant_settings_build_a_pinocchio_plant_with_friction_and_keep_the_model_clean(two_link):
    plant = PlantSettings(damping=0.5, friction=[1.0, 0.5]).build(two_link)
    assert isinstance(plant, PinocchioPlant) and plant.robot is two_link  # the same model: only f_p differs
    np.testing.assert_array_equal(plant.damping, [0.5, 0.5])
    np.testing.assert_array_equal(plant.friction, [1.0, 0.5])
    assert PlantSettings(damping=0.5).changes_model and not PlantSettings().changes_model
    setup = TrialSetup.build(two_link, *_args(), duration=0.1, digital=DigitalSettings(), plant=plant)
    assert setup.plant is plant  # kept, although its model is the controller's
    with pytest.raises(p.ParameterError, match="plant friction must be a number or 2 numbers"):
        PlantSettings(friction=[1.0, 1.0, 1.0]).build(two_link)
    with pytest.raises(p.ParameterError, match="plant armature needs engine = 'mujoco'"):
        PlantSettings(armature=0.1)


@pytest.mark.skipif(kernel.kernel_status() != "compiled", reason="needs the compiled kernel")
@pytest.mark.parametrize("name", ["two_link", "ur5"])
def test_engines_agree_on_a_plant_with_damping_and_friction(name):
    """The numpy plant and the compiled kernel's apply the same f_p(q̇) at every RK4 stage: same trial to 1e-9."""
    from pdtilc_pin.laws import LawContext, law_from_params

    robot = p.load_robot(name)
    n = robot.nv
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    surface = p.PredefinedTimeSurface(Ts=0.2)
    law = law_from_params("realisable", {}, LawContext(robot, np.zeros((1, n)) + 0.1))
    plant = PlantSettings(payload=0.3, damping=0.5, friction=np.linspace(0.5, 1.0, n).tolist()).build(robot)
    frictionless = PlantSettings(payload=0.3).build(robot)
    grid = TimeGrid(0.3, 1e-3)
    x0 = np.concatenate([ref.position(0.0) + 0.05, np.zeros(n)])
    kw = dict(digital=DigitalSettings(noise_q=1e-4, noise_v=1e-4), trial_index=1)
    tc = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="compiled", plant=plant, **kw)
    tp = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="python", plant=plant, **kw)
    for field in p.Trial.ARRAYS:
        a, b = getattr(tc, field), getattr(tp, field)
        scale = max(1.0, float(np.nanmax(np.abs(b))))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=field)
    free = simulate_trial(robot, ref, surface, law, x0, None, grid, engine="compiled", plant=frictionless, **kw)
    assert np.abs(free.q - tc.q).max() > 1e-4  # the friction acts
