"""The law family: the registry, each law's own expectation, engine agreement, Q-filter, user laws."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin import kernel
from pdtilc_pin.app.config import parse_config
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.laws import LAWS, FeedbackForm, LawContext, LearningLaw, QFilter, get_law, law_from_params
from pdtilc_pin.learning import trial_model
from pdtilc_pin.sim import TimeGrid, TrialSetup, simulate_trial
from test_learning import INERTIA, ONE_LINK

requires_kernel = pytest.mark.skipif(kernel.kernel_status() != "compiled", reason=kernel.kernel_status())
LEARNING = [name for name, cls in LAWS.items() if cls.learns]
FEEDBACK_ONLY = [name for name, cls in LAWS.items() if not cls.learns]


def _ctx(robot: p.Robot, ref: p.SinusoidReference, x0: np.ndarray) -> LawContext:
    qd = ref.sample(np.linspace(0.0, 10.0, 200))[0]
    return LawContext(robot, np.vstack([qd, x0[:, : robot.nv]]))


def _paper_run(
    name: str, trials: int = 4, duration: float = 4.0, engine: str = "auto", unfiltered: bool = False, **params
) -> p.ILCResult:
    robot = p.load_robot("two_link")
    ref = p.SinusoidReference.paper()
    x0 = p.paper_initial_states(trials, 2, seed=3)
    law = law_from_params(name, params, _ctx(robot, ref, x0))
    if unfiltered:
        law.q_filter = None
    surface = p.PredefinedTimeSurface.paper(Ts=2.0)
    return p.run_ilc(robot, ref, surface, law, trials=trials, duration=duration, initial_states=x0, engine=engine)


def test_registry_lists_the_shipped_laws():
    assert list(LAWS) == [
        "paper",
        "arimoto",
        "pd",
        "computed_torque",
        "realisable",
        "paper_consistent",
        "arimoto_inverse",
        "ct_ilc",
        "gradient",
        "norm_optimal",
    ]
    for name, cls in LAWS.items():
        assert cls.name == name and cls.summary
        assert get_law(name) is cls


def test_unknown_law_lists_the_registry():
    with pytest.raises(p.ConfigError, match=r"law.type = 'ilc' is not a registered law; registered laws are: paper, "):
        parse_config({"robot": {"source": "two_link"}, "law": {"type": "ilc"}})


@pytest.mark.parametrize(
    "law, message",
    [
        ({"type": "pd", "H1": [1.0, 1.0]}, r"unknown key law.H1 for law 'pd'; its keys are: Kp, Kd, omega, zeta"),
        ({"type": "pd", "Kp": [1.0, 1.0]}, r"law.Kp and law.Kd go together"),
        ({"type": "arimoto", "gamma_d": [1.0, 1.0], "gamma_p": [0, 0], "scale": 2.0}, r"law.gamma_d and law.scale"),
        ({"type": "computed_torque", "omega": -1.0}, r"law.omega must lie in \(0.0, inf\]"),
        ({"type": "paper", "margin": 0.2}, r"law.margin must lie in \(0.5, inf\]"),
        ({"type": "arimoto", "q_order": 12}, r"law.q_order must be"),
        ({"type": "paper", "pd": {"omega": "fast"}}, r"law.pd.omega must be a finite number"),
    ],
)
def test_bad_law_parameters_name_the_key_path(law, message):
    with pytest.raises(p.ConfigError, match=message):
        parse_config({"robot": {"source": "two_link"}, "law": law})


def test_gains_section_is_the_paper_law_and_excludes_law_parameters():
    config = parse_config({"robot": {"source": "two_link"}, "gains": {"H1": [1500, 800], "H2": [1500, 400]}})
    assert (config.law_type, config.law_path) == ("paper", "gains")
    with pytest.raises(p.ConfigError, match=r"\[gains\] is the legacy place"):
        parse_config({"robot": {"source": "two_link"}, "gains": {"H1": [1, 1], "H2": [9, 9]}, "law": {"type": "pd"}})


@pytest.mark.parametrize("name", list(LAWS))
@pytest.mark.parametrize("robot_name", ["two_link", "ur5"])
def test_every_law_builds_defaults_for_any_arm_and_saves_its_parameters(name, robot_name, tmp_path):
    config = parse_config(
        {"robot": {"source": robot_name}, "law": {"type": name}, "run": {"trials": 1, "duration": 0.3}}
    )
    exp, result = run_experiment(config, progress=None)
    assert exp.law.name == name and exp.law.n == exp.robot.nv
    form = exp.law.form()
    assert isinstance(form, FeedbackForm) and form.n == exp.robot.nv
    result.save(tmp_path / "run")
    meta = p.ILCResult.load(tmp_path / "run").meta["law"]
    assert meta["name"] == name and meta == {"type": type(exp.law).__name__, **exp.law.to_dict()}


@pytest.mark.parametrize("name", LEARNING)
def test_learning_laws_reduce_the_error_on_the_paper_arm(name):
    # The realisable law's default nominal feedforward tracks from trial 1; model-free, it must learn.
    result = _paper_run(name, trials=5, **({"feedforward": 0} if name == "realisable" else {}))
    worst = result.mae_after_ts.max(axis=1)
    if name == "ct_ilc":  # computed torque on the exact model: nothing to learn, the floor must hold
        assert np.all(worst < 1e-7), worst
        return
    # Gradient ILC takes first-order steps, spent mostly on the 4-rad start of the paper's x0: measured
    # 0.151 → 0.034 in 4 updates (docs/model_based.md); it must still learn, monotonically.
    assert worst[-1] < worst[0] / (4 if name == "gradient" else 20), worst
    assert np.all(worst[2:] <= worst[1] * 1.05), worst


def test_pd_matches_the_critically_damped_closed_form():
    """One joint of inertia I, no gravity, a constant set point: Kp = ω²·I, Kd = 2ω·I gives
    I·ë + Kd·ė + Kp·e = 0, so e(t) = (e0 + (ė0 + ω·e0)·t)·exp(−ω·t)."""
    robot = p.load_robot(ONE_LINK)
    omega = 6.0
    law = p.PDFeedback([omega**2 * INERTIA], [2 * omega * INERTIA])
    ref = p.SinusoidReference(amplitude=0.0, omega=1.0, offset=0.3)
    grid = TimeGrid(2.0, 1e-3)
    x0 = np.array([1.1, -0.4])
    trial = simulate_trial(robot, ref, p.PredefinedTimeSurface(Ts=1.0), law, x0, None, grid)
    e0, ed0 = 1.1 - 0.3, -0.4
    expected = (e0 + (ed0 + omega * e0) * grid.times) * np.exp(-omega * grid.times)
    np.testing.assert_allclose(trial.e[:, 0], expected, rtol=0, atol=1e-9)


def test_computed_torque_with_the_true_model_obeys_the_linear_error_ode():
    """Full two-link dynamics with gravity, the model exact: every joint follows
    e(t) = (e0 + (ė0 + ω·e0)·t)·exp(−ω·t), decoupled."""
    robot = p.load_robot("two_link")
    omega = 8.0
    law = p.ComputedTorque(np.full(2, omega**2), np.full(2, 2 * omega))
    ref = p.SinusoidReference.paper()
    grid = TimeGrid(2.0, 1e-3)
    x0 = np.array([0.5, 0.2, -1.0, 2.0])
    trial = simulate_trial(robot, ref, p.PredefinedTimeSurface(Ts=1.0), law, x0, None, grid)
    e0 = x0[:2] - ref.position(0.0)
    ed0 = x0[2:] - ref.velocity(0.0)
    t = grid.times[:, None]
    expected = (e0 + (ed0 + omega * e0) * t) * np.exp(-omega * t)
    np.testing.assert_allclose(trial.e, expected, rtol=0, atol=1e-8)
    # The torque is the exact inverse dynamics of the commanded acceleration.
    aref = ref.acceleration(0.5) - 2 * omega * trial.edot[500] - omega**2 * trial.e[500]
    tau = robot.inverse_dynamics(trial.q[500], trial.v[500], aref)
    np.testing.assert_allclose(trial.u[500], tau, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("name", FEEDBACK_ONLY)
def test_feedback_only_laws_keep_a_zero_memory(name):
    robot = p.load_robot("two_link")
    ref = p.SinusoidReference.paper()
    x0 = p.paper_initial_states(2, 2, seed=3)
    law = law_from_params(name, {}, _ctx(robot, ref, x0))
    args = (robot, ref, p.PredefinedTimeSurface.paper(Ts=1.0), law)
    both = p.run_ilc(*args, trials=2, duration=2.0, initial_states=x0)
    alone = p.run_ilc(*args, trials=1, duration=2.0, initial_states=x0[1:])
    # No memory: trial 2 is the law's response from its own initial state alone.
    np.testing.assert_array_equal(both.trials[1].u, alone.trials[0].u)
    assert np.all(law.next_memory(np.ones((3, 2)), both.trials[0]) == 0.0)


@requires_kernel
@pytest.mark.parametrize("name", list(LAWS))
@pytest.mark.parametrize("robot_name", ["two_link", "panda"])
def test_engines_agree_for_every_law(name, robot_name):
    robot = p.load_robot(robot_name)
    n = robot.nv
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    x0 = np.concatenate([np.full(n, 0.2), np.full(n, -0.3)])[None, :].repeat(2, axis=0)
    x0[1] *= -1
    law = law_from_params(name, {}, _ctx(robot, ref, x0))
    grid = TimeGrid(0.3, 1e-3)
    # ε = 1e-4 keeps φ'(e) bounded where e crosses 0: with the default ε the paper law amplifies
    # rounding there (the engines then differ at 1e-8, see docs on numerics); the other laws ignore ε.
    surface = p.PredefinedTimeSurface(Ts=0.2, alpha=50.0, eps=1e-4)
    if law.needs_linearisation:
        law.bind(trial_model(TrialSetup(robot, ref, surface, grid)))
    mem = {"compiled": np.zeros((grid.steps + 1, n)), "python": np.zeros((grid.steps + 1, n))}
    for k in range(2):
        trials = {
            engine: simulate_trial(robot, ref, surface, law, x0[k], mem[engine], grid, engine=engine) for engine in mem
        }
        # paper_consistent's default gains are full matrices (∝ M̄): Eigen and numpy sum their products in
        # another order (1e-17 apart early on, measured). On Panda this law tracks closely enough after Ts
        # (trial 1: max |e| 1.8e-4 rad, 1.3e-3 with diagonal gains) for the exact surface's uncapped slope
        # φ'(e) to make trial 2 locally unstable: a 1e-13 relative change of the memory grows to 5.5e-4 rad/s
        # in v by t = 0.3 s (6.5e-14 with diagonal gains; measured, docs/digital.md "The slope is not capped
        # inside S"). So up to 0.9·Ts the engines must agree to 1e-9; the whole trial is checked with the
        # diagonal gains (coupled = 0), where the engines are bit-identical.
        early = grid.times <= (0.9 * surface.Ts if name == "paper_consistent" else np.inf)
        for field in ("q", "v", "qdd", "u", "e", "s", "sdot"):
            a, b = getattr(trials["compiled"], field), getattr(trials["python"], field)
            scale = max(1.0, float(np.abs(b).max()))
            np.testing.assert_allclose(a[early], b[early], rtol=0, atol=1e-9 * scale, err_msg=field)
        mem = {engine: law.next_memory(mem[engine], trials[engine]) for engine in mem}


@requires_kernel
def test_engines_agree_for_the_diagonal_paper_consistent_law_over_the_whole_trial():
    robot = p.load_robot("panda")
    n = robot.nv
    ref = p.SinusoidReference(amplitude=np.full(n, 0.3), omega=np.linspace(1.0, 2.0, n), offset=0.1)
    x0 = np.concatenate([np.full(n, 0.2), np.full(n, -0.3)])
    law = law_from_params("paper_consistent", {"coupled": 0}, _ctx(robot, ref, x0[None]))
    grid = TimeGrid(0.3, 1e-3)
    surface = p.PredefinedTimeSurface(Ts=0.2, alpha=50.0, eps=1e-4)
    memory = np.zeros((grid.steps + 1, n))
    trials = {e: simulate_trial(robot, ref, surface, law, x0, memory, grid, engine=e) for e in ("compiled", "python")}
    for field in ("q", "v", "u", "s"):
        a, b = getattr(trials["compiled"], field), getattr(trials["python"], field)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, float(np.abs(b).max())), err_msg=field)


def test_q_filter_is_zero_phase_and_low_pass():
    dt, t = 1e-3, np.arange(0, 4.0, 1e-3)
    slow, fast = np.sin(2 * np.pi * 1.0 * t), np.sin(2 * np.pi * 80.0 * t)
    out = QFilter(10.0, order=2).apply(np.column_stack([slow, fast]), dt)
    middle = slice(500, -500)  # away from the ends' transients
    np.testing.assert_allclose(out[middle, 0], slow[middle], atol=2e-3)  # no lag, no attenuation at 1 Hz
    assert np.abs(out[middle, 1]).max() < 0.02  # 80 Hz: |H|² of a 2nd-order Butterworth at 8× cutoff ≈ 2.4e-4
    with pytest.raises(p.ParameterError, match=r"Q-filter cutoff 600 Hz must be below the Nyquist frequency 500 Hz"):
        QFilter(600.0).apply(np.zeros((10, 1)), dt)
    with pytest.raises(p.ParameterError, match=r"Q-filter cutoff 0.1 Hz is below half a cycle over the trial \(2 s\)"):
        QFilter(0.1).apply(np.zeros((2001, 1)), dt)


def test_q_filter_smooths_the_learned_memory():
    # omega = 10: a soft feedback, so that the roughness of u is the memory's (the budget's gains dominate it).
    plain = _paper_run("arimoto", trials=2, duration=2.5, omega=10.0, unfiltered=True)
    filtered = _paper_run("arimoto", trials=2, duration=2.5, omega=10.0, q_filter=5.0)
    rough = lambda r: np.abs(np.diff(r.trials[1].u, 2, axis=0)).max()  # noqa: E731
    assert rough(filtered) < rough(plain)
    assert filtered.meta["law"]["q_filter"] == {"cutoff_hz": 5.0, "order": 2}


class _ScaledPD(LearningLaw):
    """A user's law written against feedback() only: numpy engine."""

    name = "user_scaled_pd"
    learns = False

    def __init__(self, n: int, gain: float) -> None:
        super().__init__(n)
        self.gain = gain

    def feedback(self, memory, sig):
        return memory - self.gain * (sig.e + 0.2 * sig.edot)

    def update(self, memory, trial):
        return memory


def test_a_user_law_without_a_form_runs_on_numpy_with_one_warning():
    robot = p.load_robot("two_link")
    args = (robot, p.SinusoidReference.paper(), p.PredefinedTimeSurface(Ts=0.1), _ScaledPD(2, 400.0))
    with pytest.warns(p.PdtilcWarning, match=r"_ScaledPD has no generic feedback form .* numpy engine") as record:
        p.run_ilc(*args, trials=2, duration=0.2, seed=0)
    assert len([w for w in record if "_ScaledPD" in str(w.message)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p.run_ilc(*args, trials=1, duration=0.2, seed=0)  # said once only
    with pytest.raises(p.ParameterError, match=r"engine='compiled' cannot run this trial: the law _ScaledPD"):
        p.run_ilc(*args, trials=1, duration=0.2, seed=0, engine="compiled")


def test_a_registered_user_law_is_usable_from_a_config():
    class Gentle(p.PDFeedback):
        name = "gentle_pd"

        @classmethod
        def from_params(cls, params, ctx, *, path="law"):
            return cls(np.full(ctx.robot.nv, params.get("k", 100.0)), np.full(ctx.robot.nv, 20.0))

    p.register_law(Gentle)
    try:
        exp = build_experiment(parse_config({"robot": {"source": "two_link"}, "law": {"type": "gentle_pd"}}))
        assert isinstance(exp.law, Gentle)
        with pytest.raises(ValueError, match="already registered"):
            p.register_law(type("Other", (p.PDFeedback,), {"name": "gentle_pd"}))
    finally:
        del LAWS["gentle_pd"]


@pytest.mark.parametrize("name", ["paper", "arimoto"])
def test_resume_continues_bit_identically(name):
    robot = p.load_robot("two_link")
    ref = p.SinusoidReference.paper()
    x0 = p.paper_initial_states(3, 2, seed=5)
    law = law_from_params(name, {}, _ctx(robot, ref, x0))
    args = (robot, ref, p.PredefinedTimeSurface.paper(Ts=0.5), law)
    kw = {"duration": 1.0, "initial_states": x0}
    whole = p.run_ilc(*args, trials=3, **kw)
    part = p.run_ilc(*args, trials=1, initial_states=x0[:1], duration=1.0)
    resumed = p.run_ilc(*args, trials=3, resume=part, **kw)
    for a, b in zip(whole.trials, resumed.trials):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.q, b.q)
    other = p.run_ilc(robot, ref, p.PredefinedTimeSurface.paper(Ts=0.4), law, trials=1, duration=1.0, seed=1)
    with pytest.raises(p.ResumeError, match="cannot resume: the saved run has surface"):
        p.run_ilc(*args, trials=3, resume=other, **kw)


def test_the_adding_a_law_page_runs_as_written():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "adding-a-law.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", text, re.S)
    assert code, "docs/adding-a-law.md has no python example"
    try:
        exec(code.group(1), {})
        assert "p_type" in LAWS
        doc = {"robot": {"source": "two_link"}, "law": {"type": "p_type"}, "run": {"trials": 3, "duration": 2.0}}
        exp, result = run_experiment(parse_config(doc), progress=None)
        worst = result.mae_after_ts.max(axis=1)
        assert exp.law.name == "p_type" and worst[-1] < worst[0]
    finally:
        LAWS.pop("p_type", None)
