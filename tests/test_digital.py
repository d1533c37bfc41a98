"""The digital mode: the controller object, sensors, actuators, plant, and the two laws in it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pdtilc_pin as p
from pdtilc_pin.controller import Controller
from pdtilc_pin.laws import LawContext, RealisablePTILC, law_from_params
from pdtilc_pin.laws.realisable import sampled_loop_bound
from pdtilc_pin.sim import DigitalSettings, TimeGrid, draw_trial_noise, plant_robot, run_digital_trial

REF = p.SinusoidReference.paper()
SURFACE = p.PredefinedTimeSurface.paper(Ts=0.1)


def _law(robot: p.Robot, **params) -> RealisablePTILC:
    law = law_from_params("realisable", params, LawContext(robot, np.array([[0.0, 1.0], [1.0, 0.0]])))
    assert isinstance(law, RealisablePTILC)
    return law


def test_plant_payload_and_mass_scale(two_link):
    plant = plant_robot(two_link, payload=2.0, mass_scale=1.2)
    assert plant.total_mass == pytest.approx(1.2 * two_link.total_mass + 2.0, rel=1e-12)
    assert plant_robot(two_link) is two_link
    # The payload sits at the end-effector frame: its point-mass inertia adds m·J_vᵀ·J_v to M(q).
    q = np.array([0.3, -0.7])
    fid = two_link.frame_id(two_link.end_effector_frame())
    jac = pin.computeFrameJacobian(two_link.model, two_link.data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    only_payload = plant_robot(two_link, payload=2.0)
    np.testing.assert_allclose(
        only_payload.mass_matrix(q) - two_link.mass_matrix(q), 2.0 * jac.T @ jac, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(plant_robot(two_link, mass_scale=1.2).mass_matrix(q), 1.2 * two_link.mass_matrix(q))
    with pytest.raises(p.ParameterError, match="payload"):
        plant_robot(two_link, payload=-1.0)


def test_controller_driven_step_by_step_reproduces_the_simulated_trial(two_link):
    """A hand-written sampled loop around the public Controller gives the simulator's trials bit for bit."""
    law = _law(two_link)
    settings = DigitalSettings(
        noise_q=1e-4, noise_v=1e-4, encoder_counts=2**16, torque_limit=(60.0, 15.0), substeps=1, nonrepetitive=2.0
    )
    plant = plant_robot(two_link, payload=0.5)
    grid = TimeGrid(0.2, settings.period)
    x0s = [np.array([0.4, 0.9, 1.0, -2.0]), np.array([-0.2, 1.3, 0.0, 1.0])]
    sim = p.run_ilc(
        two_link, REF, SURFACE, law, trials=2, duration=0.2, initial_states=np.array(x0s), digital=settings, plant=plant
    )

    ctrl = Controller(two_link, REF, SURFACE, law, period=1e-3, duration=0.2, torque_limit=(60.0, 15.0))
    step_q = 2 * np.pi / 2**16
    for k, x0 in enumerate(x0s, start=1):
        noise = draw_trial_noise(settings, grid.steps + 1, 2, k)
        q, v = x0[:2].copy(), x0[2:].copy()
        ctrl.start_trial()
        h = grid.dt
        for i in range(grid.steps + 1):
            u = ctrl.step(i * h, np.round(q / step_q) * step_q + noise.q[i], v + noise.v[i])
            assert np.all(np.abs(u) <= [60.0, 15.0])
            if i == grid.steps:
                break
            t = i * h
            d = [noise.disturbance(np.array([t + c]))[0] for c in (0.0, 0.5 * h, h)]
            f = plant.forward_dynamics
            a1 = f(q, v, u + d[0])
            a2 = f(q + 0.5 * h * v, v + 0.5 * h * a1, u + d[1])
            a3 = f(q + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2, u + d[1])
            a4 = f(q + h * (v + 0.5 * h * a2), v + h * a3, u + d[2])
            q, v = (
                q + h / 6 * (v + 2 * (v + 0.5 * h * a1) + 2 * (v + 0.5 * h * a2) + v + h * a3),
                v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4),
            )
        trial = ctrl.end_trial()
        np.testing.assert_array_equal(sim.trials[k - 1].x0, x0)  # the true initial state (the controller: measured)
        for name in ("q", "v", "qdd", "u", "e", "edot", "s", "sdot", "s0"):
            np.testing.assert_allclose(
                getattr(trial, name), getattr(sim.trials[k - 1], name), rtol=0, atol=1e-10, err_msg=name
            )
    assert np.any(np.abs(sim.trials[0].u) == [60.0, 15.0]), "the limit should be active in this test"


def test_saturation_sample_by_sample_and_the_stored_torque(two_link):
    """|u| ≤ limit at every sample; the plant gets exactly the stored (saturated) torque; the paper law stores it."""
    settings = DigitalSettings(torque_limit=(20.0, 5.0))
    grid = TimeGrid(0.1, 1e-3)
    ctrl = settings.controller(two_link, REF, SURFACE, _law(two_link), 0.1)
    record: dict[str, np.ndarray] = {}
    noise = draw_trial_noise(settings, grid.steps + 1, 2, 1)
    trial = run_digital_trial(two_link, ctrl, np.array([0.5, 0.5, 2.0, 2.0]), settings, noise, record=record)
    assert np.all(np.abs(trial.u) <= [20.0, 5.0])
    assert np.sum(np.abs(trial.u) == [20.0, 5.0]) > 10
    np.testing.assert_array_equal(record["torque"][:-1], trial.u[:-1])
    paper = p.PDTypeILC.paper()
    np.testing.assert_array_equal(paper.next_memory(np.zeros_like(trial.u), trial), trial.u)


@pytest.mark.parametrize("sensor, actuator", [(1, 0), (2, 0), (0, 2)])
def test_delays_shift_by_exactly_the_given_samples(two_link, sensor, actuator):
    settings = DigitalSettings(sensor_delay=sensor, actuator_delay=actuator)
    grid = TimeGrid(0.1, 1e-3)
    ctrl = settings.controller(two_link, REF, SURFACE, _law(two_link), 0.1)
    record: dict[str, np.ndarray] = {}
    noise = draw_trial_noise(settings, grid.steps + 1, 2, 1)
    trial = run_digital_trial(two_link, ctrl, np.array([0.1, 0.9, 0.5, 0.0]), settings, noise, record=record)
    d = sensor
    np.testing.assert_array_equal(trial.q[d:], record["q"][: len(record["q"]) - d])
    np.testing.assert_array_equal(trial.v[d:], record["v"][: len(record["v"]) - d])
    np.testing.assert_array_equal(trial.q[:d], np.repeat(record["q"][:1], d, axis=0))
    a = actuator
    np.testing.assert_array_equal(record["torque"][a:-1], trial.u[: grid.steps - a])
    assert not np.any(record["torque"][:a])


def test_noise_is_seeded_and_new_every_trial():
    s = DigitalSettings(noise_q=1e-3, noise_v=2e-3, nonrepetitive=1.5, seed=4)
    a, b, c = draw_trial_noise(s, 500, 3, 1), draw_trial_noise(s, 500, 3, 1), draw_trial_noise(s, 500, 3, 2)
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q, c.q) and not np.array_equal(a.amplitude, c.amplitude)
    assert np.std(a.q) == pytest.approx(1e-3, rel=0.1) and np.std(a.v) == pytest.approx(2e-3, rel=0.1)
    assert np.all(np.abs(a.amplitude) <= 1.5)


@pytest.mark.parametrize("check", [False, True])
def test_the_paper_law_diverges_in_digital_mode_and_says_why(two_link, check):
    """Simulated: it leaves the bound within a few periods; checked (the default): refused at once, same reason."""
    with pytest.raises(p.DivergenceError) as info:
        p.run_ilc(
            two_link,
            REF,
            SURFACE,
            p.PDTypeILC.paper(),
            trials=3,
            duration=0.2,
            seed=0,
            digital=DigitalSettings(check_stability=check),
        )
    err = info.value
    msg = str(err)
    assert err.trial == 1 and err.time <= (0.0 if check else 0.0021)  # simulated: within 2 ms
    for phrase in (
        "positive feedback on S",
        "eig(M⁻¹·K)",
        "Re s = ln|μ|/Tc",
        "Tc = 0.001 s",
        "Theorem 3 needs every μ > 2",
        "realisable",
    ):
        assert phrase in msg, phrase
    assert ("checked before the trial" in msg) == check and ("diverged in digital mode" in msg) != check
    # The μ in the message are those of M⁻¹·H2 at the first state: all above 2 (Theorem 3 holds).
    q0 = p.paper_initial_states(3, 2, 0)[0, :2]
    mu = np.sort(np.linalg.eigvals(np.linalg.solve(two_link.mass_matrix(q0), p.PDTypeILC.paper().H2)).real)
    assert mu.min() > 2 and f"{mu.max():.4g}" in msg
    assert isinstance(err.partial, p.ILCResult) and len(err.partial) == 0


def test_a_divergence_keeps_the_finished_trials(two_link):
    x0 = np.array([[0.0, 1.0, 3.0, 0.0], [0.0, 1.0, 30.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    with pytest.raises(p.DivergenceError) as info:
        p.run_ilc(
            two_link,
            REF,
            SURFACE,
            _law(two_link),
            trials=3,
            duration=0.2,
            initial_states=x0,
            digital=DigitalSettings(),
            divergence_bound=20.0,
        )
    assert info.value.trial == 2 and len(info.value.partial) == 1


def test_sampled_loop_bound_is_the_stability_edge():
    """x_(i+1) = x_i − g·x_(i−d) is stable just below 2·sin(π/(2(2d+1))) and unstable just above."""
    for d in (0, 1, 2, 3):
        g = sampled_loop_bound(d)
        for factor, stable in ((0.98, True), (1.02, False)):
            poly = np.zeros(d + 2)
            poly[0], poly[1] = 1.0, -1.0
            poly[-1] += factor * g
            assert (np.max(np.abs(np.roots(poly))) < 1.0) == stable, (d, factor)


def test_realisable_law_evidence_on_the_paper_arm(two_link):
    """Short version of benchmarks/digital_evidence.py: noisy digital loop, learns in 2 trials, no drift."""
    surface = p.PredefinedTimeSurface.paper(Ts=0.8)
    law = _law(two_link)
    result = p.run_ilc(
        two_link,
        REF,
        surface,
        law,
        trials=5,
        duration=2.0,
        seed=0,
        transient_s=1.0,
        digital=DigitalSettings(noise_q=1e-4, noise_v=1e-4),
    )
    mae = result.mae_after_ts
    assert np.all(mae[1:] < 1e-3), mae
    assert np.all(mae[0] > mae[-1])
    peak = result.peak_torque_after_transient
    np.testing.assert_array_less(np.abs(peak[-1] - peak[2]) / peak[2], 0.10)
    # Theorem-3-form condition on the nominal model: ρ = |1 − γ| = 0 with γ = 1.
    assert np.all(result.rho_max < 1.0)


def test_controller_save_and_restore(two_link, tmp_path):
    law = _law(two_link)
    a = Controller(two_link, REF, SURFACE, law, period=1e-3, duration=0.05)
    a.memory = np.random.default_rng(0).normal(size=a.memory.shape)
    a.trials = 3
    a.save(tmp_path / "m.npz")
    b = Controller(two_link, REF, SURFACE, law, period=1e-3, duration=0.05)
    b.restore(tmp_path / "m.npz")
    np.testing.assert_array_equal(a.memory, b.memory)
    assert b.trials == 3
    c = Controller(two_link, REF, SURFACE, law, period=1e-3, duration=0.06)
    with pytest.raises(p.ParameterError, match="duration"):
        c.restore(tmp_path / "m.npz")


def test_controller_refuses_out_of_order_steps(two_link):
    ctrl = Controller(two_link, REF, SURFACE, _law(two_link), period=1e-3, duration=0.01)
    with pytest.raises(p.ParameterError, match="start_trial"):
        ctrl.step(0.0, [0, 1], [0, 0])
    ctrl.start_trial()
    with pytest.raises(p.ParameterError, match="step 0 is at t = 0"):
        ctrl.step(0.002, [0, 1], [0, 0])
    with pytest.raises(p.ParameterError, match="acceleration"):
        Controller(two_link, REF, SURFACE, _law(two_link), period=1e-3, duration=0.01, acceleration="magic")


def test_readme_robustness_table_is_the_generated_file():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "README.md").read_text(encoding="utf-8")
    block = text.split("<!-- robustness:begin -->\n", 1)[1].split("<!-- robustness:end -->", 1)[0]
    generated = (root / "docs" / "robustness" / "robustness.md").read_text(encoding="utf-8")
    assert block.strip() == generated.strip()
    rows = {tuple(c.strip() for c in line.split(" | ")[:2]): line for line in generated.splitlines()}
    assert "| diverged (trial 1) |" in rows[("| digital", "paper (paper's gains)")]
    assert "| yes |" in rows[("| digital + noise", "realisable")]
    payload = rows[("| + 20 % payload", "realisable")].rstrip(" |").split(" | ")
    assert float(payload[-2]) == 0.0 and float(payload[-1]) > 0.5  # ρ with the model's M̂ and with the plant's M


def test_readme_controller_loop_runs(two_link):
    """The README's loop, on the paper's arm with a simulated read_state/send_torque (one short trial)."""
    ref = p.SinusoidReference.paper()
    law = p.RealisablePTILC(two_link, Ks=[1000.0, 50.0])
    ctrl = p.Controller(two_link, ref, p.PredefinedTimeSurface(Ts=0.05), law, period=1e-3, duration=0.1)
    state = {"q": np.array([0.0, 1.0]), "v": np.array([3.0, 0.0])}

    def send_torque(u):
        a = two_link.forward_dynamics(state["q"], state["v"], u)  # explicit Euler stands in for the robot
        state["q"], state["v"] = state["q"] + 1e-3 * state["v"], state["v"] + 1e-3 * a

    ctrl.start_trial()
    for i in range(ctrl.samples):
        send_torque(ctrl.step(i * ctrl.period, state["q"], state["v"]))
    trial = ctrl.end_trial()
    assert ctrl.trials == 1 and np.any(ctrl.memory) and np.all(np.isfinite(trial.u))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_realisable_law_evidence_on_ur5_and_panda(name):
    """Short version of benchmarks/digital_evidence.py (3 of its 30 trials) on the default config of each arm."""
    from pdtilc_pin.app.config import parse_config
    from pdtilc_pin.app.experiment import run_experiment

    doc = {
        "robot": {"source": name},
        "law": {"type": "realisable"},
        "run": {"trials": 3},
        "controller": {"mode": "digital"},
        "sensors": {"noise_q": 1e-4, "noise_v": 1e-4},
    }
    _, result = run_experiment(parse_config(doc), progress=None)
    mae = result.mae_after_ts
    assert np.all(mae[1:] < 1e-3), mae
    peak = result.peak_torque_after_transient
    np.testing.assert_array_less(np.abs(peak[-1] - peak[1]) / peak[1], 0.10)
