"""Experiment configuration files (TOML): validated, with defaults for any arm.

Only ``[robot] source`` is required. Every key is checked: an unknown key, a wrong
type or an out-of-range value raises :class:`~pdtilc_pin.exceptions.ConfigError` with
the key's path (``run.trials``) and what is allowed. Example::

    [robot]
    source = "panda"                  # shipped name, example-robot-data name or URDF path

    [run]
    trials = 5
    duration = 10.0                   # [s]

Relative paths (``robot.source``, ``output.dir``) are resolved against the config file's
folder. See ``src/pdtilc_pin/app/configs/paper.toml`` for every key.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ..controller import ACCELERATION_ESTIMATES
from ..exceptions import ConfigError, MemoryLimitError, PdtilcError
from ..laws import LAWS, PDTypeILC, get_law
from ..laws.base import ParamSpec
from ..references import reference_class, reference_config_keys, reference_config_types
from ..sim import ENGINES, MODES, DigitalSettings, PlantSettings, trial_step
from ..sim.plant import MUJOCO_INTEGRATORS, PLANT_ENGINES
from ..sim.servo import ServoSettings
from ..storage import check_run_memory
from ..surface import PredefinedTimeSurface

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_DIGITAL = DigitalSettings()
"""The digital mode's defaults, stated once in :class:`~pdtilc_pin.sim.digital.DigitalSettings`."""
_PLANT = PlantSettings()
"""The plant's defaults, stated once in :class:`~pdtilc_pin.sim.setup.PlantSettings`."""
_SURFACE: dict[str, Any] = {f.name: f.default for f in fields(PredefinedTimeSurface) if f.name != "Ts"}
"""The surface's defaults, stated once in :class:`~pdtilc_pin.surface.PredefinedTimeSurface`."""

_SECTION_FIELDS = {
    "digital_settings": tuple(f.name for f in fields(DigitalSettings) if f.name not in ("seed", "torque_limit")),
    "plant": tuple(f.name for f in fields(PlantSettings) if f.name != "engine"),  # run.engine is another key
}
"""The typed sections' fields, readable (and overridable) under their own names: ``config.period``."""

__all__ = ["ExperimentConfig", "load_config", "parse_config", "shipped_configs"]

Number = (int, float)


def _type_name(value: object) -> str:
    return type(value).__name__


def _as_floats(value: object, path: str, length: int | None = None) -> tuple[float, ...]:
    """A number or a non-empty list of finite numbers (of ``length`` entries if given)."""
    items = [value] if isinstance(value, Number) and not isinstance(value, bool) else value
    if (
        not isinstance(items, list)
        or not items
        or not all(isinstance(x, Number) and not isinstance(x, bool) and math.isfinite(x) for x in items)
    ):
        raise ConfigError(f"{path} must be a number or a non-empty list of numbers, got {value!r}")
    if length is not None and len(items) != length:
        raise ConfigError(f"{path} must have {length} entries, got {len(items)}: {value!r}")
    return tuple(float(x) for x in items)


class _Section:
    """Reads one table of the config, remembering which keys were used."""

    def __init__(self, name: str, table: object, allowed: tuple[str, ...]) -> None:
        if not isinstance(table, Mapping):
            raise ConfigError(f"[{name}] must be a table, got {_type_name(table)} {table!r}")
        unknown = sorted(set(table) - set(allowed))
        if unknown:
            raise ConfigError(f"unknown key {name}.{unknown[0]!s}; valid keys in [{name}] are: {', '.join(allowed)}")
        self.name, self.table = name, dict(table)

    def path(self, key: str) -> str:
        return f"{self.name}.{key}"

    def has(self, key: str) -> bool:
        return key in self.table

    def number(
        self,
        key: str,
        default: float | None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
    ) -> float | None:
        if key not in self.table:
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, Number) or not math.isfinite(value):
            raise ConfigError(f"{self.path(key)} must be a finite number, got {_type_name(value)} {value!r}")
        value = float(value)
        bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
        bad_hi = hi is not None and (value >= hi if hi_open else value > hi)
        if bad_lo or bad_hi:
            left = "(" if lo_open else "["
            right = ")" if hi_open else "]"
            interval = f"{left}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}{right}"
            raise ConfigError(f"{self.path(key)} must lie in {interval}, got {value!r}")
        return value

    def integer(self, key: str, default: int | None, *, lo: int = 1) -> int | None:
        if key not in self.table:
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{self.path(key)} must be an integer, got {_type_name(value)} {value!r}")
        if value < lo:
            raise ConfigError(f"{self.path(key)} must be >= {lo}, got {value!r}")
        return value

    def string(self, key: str, default: str | None, *, choices: tuple[str, ...] | None = None) -> str | None:
        if key not in self.table:
            return default
        value = self.table[key]
        if not isinstance(value, str):
            raise ConfigError(f"{self.path(key)} must be a string, got {_type_name(value)} {value!r}")
        if choices is not None and value not in choices:
            raise ConfigError(f"{self.path(key)} must be one of {', '.join(map(repr, choices))}; got {value!r}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        if key not in self.table:
            return default
        value = self.table[key]
        if not isinstance(value, bool):
            raise ConfigError(f"{self.path(key)} must be true or false, got {_type_name(value)} {value!r}")
        return value

    def floats(self, key: str, *, length: int | None = None) -> tuple[float, ...] | None:
        """A number or a list of numbers (one per joint)."""
        if key not in self.table:
            return None
        return _as_floats(self.table[key], self.path(key), length)

    def matrix(self, key: str) -> tuple[tuple[float, ...], ...] | tuple[float, ...] | None:
        """A list of numbers (a diagonal) or a list of equal-length lists (a matrix)."""
        if key not in self.table:
            return None
        value = self.table[key]
        if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
            rows = [_as_floats(r, self.path(key)) for r in value]
            if len({len(r) for r in rows}) != 1:
                raise ConfigError(f"{self.path(key)} rows must all have the same length, got {value!r}")
            return tuple(rows)
        return self.floats(key)


@dataclass(frozen=True)
class ExperimentConfig:
    """A validated experiment. ``None`` means "derive a default from the robot"."""

    robot: str
    locked_joints: tuple[str, ...] | dict[str, float] | None = None
    gravity: tuple[float, ...] | None = None
    reference_type: str = "sinusoid"
    reference_params: dict[str, Any] = field(default_factory=dict, compare=False)
    check_limits: bool = True
    Ts: float | None = None
    lam: float = _SURFACE["lam"]
    a: float = _SURFACE["a"]
    b: float = _SURFACE["b"]
    alpha: float = _SURFACE["alpha"]
    t_delta: float | None = _SURFACE["t_delta"]
    eps: float | None = _SURFACE["eps"]  # None: tied to dt (PredefinedTimeSurface.step_eps)
    law_type: str = "paper"
    law_params: dict[str, Any] = field(default_factory=dict)
    law_path: str = "law"
    law_tables: dict[str, dict[str, Any]] = field(default_factory=dict)
    trials: int = 5
    duration: float = 10.0
    dt: float = 1e-3
    seed: int | None = 0
    engine: str = "auto"
    initial_mode: str = "auto"
    position_fraction: float = 0.1
    velocity_fraction: float = 0.1
    spread: float = 10.0
    initial_states: tuple[tuple[float, ...], ...] | None = None
    disturbance: str = "none"
    disturbance_amplitude: tuple[float, ...] | None = None
    disturbance_omega: tuple[float, ...] | None = None
    disturbance_offset: tuple[float, ...] | None = None
    out: str | None = None
    html: bool = False
    source_file: str | None = field(default=None, compare=False)
    mode: str = "ideal"
    digital_settings: DigitalSettings = _DIGITAL
    torque_limit: tuple[float, ...] | str | None = None  # None: the URDF's efforts; "none": no limit
    plant: PlantSettings = _PLANT

    def __getattr__(self, name: str) -> Any:
        """A typed section's field under its own name (``config.period``, ``config.payload``)."""
        for section, names in _SECTION_FIELDS.items():
            if name in names:
                return getattr(object.__getattribute__(self, section), name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def step(self) -> float:
        """The trial's step [s]: controller.period in digital mode, else run.dt (:func:`~pdtilc_pin.sim.trial_step`)."""
        return trial_step(self.dt, self.digital_settings if self.mode == "digital" else None)

    def robot_source(self) -> str:
        """The robot source, with a relative URDF path resolved against the config file."""
        if self.source_file and (self.robot.endswith((".urdf", ".xml")) or "/" in self.robot):
            path = Path(self.robot)
            if not path.is_absolute():
                return str(Path(self.source_file).parent / path)
        return self.robot

    def base_dir(self) -> Path | None:
        """The config file's folder (relative file paths, e.g. ``reference.file``, start there)."""
        return Path(self.source_file).parent if self.source_file else None

    def output_dir(self, command: str = "run") -> Path:
        """Where ``pdtilc COMMAND`` writes by default (docs/conventions.md, one rule for every command).

        With ``[output] dir`` (relative to the config file's folder): that folder for ``run``, its
        sub-folder ``<dir>/<command>`` for the others (compare, dryrun, robustness). Without it:
        ``results/<command>/<config name>`` under the current directory, the name being the config
        file's stem (``paper`` for the shipped paper config).
        """
        if self.out:
            return Path(self.out) if command == "run" else Path(self.out) / command
        name = Path(self.source_file).stem if self.source_file else Path(self.robot).stem
        return Path("results") / command / name

    def for_law(self, name: str) -> ExperimentConfig:
        """The same experiment with law ``name``: its parameters from [law] or [law.<name>], else defaults."""
        get_law(name, path="--laws")
        if name == self.law_type:
            return self
        return replace(self, law_type=name, law_params=dict(self.law_tables.get(name, {})), law_path=f"law.{name}")

    def with_overrides(self, **changes: Any) -> ExperimentConfig:
        """A copy with overrides (None values are ignored), re-validated.

        A typed section's field may be given under its own name (``period=2e-3``, ``payload=1.0``).
        """
        given = {k: v for k, v in changes.items() if v is not None}
        _check_overrides(given)
        for section, names in _SECTION_FIELDS.items():
            part = {k: given.pop(k) for k in names if k in given}
            if part:
                try:
                    given[section] = replace(given.get(section, getattr(self, section)), **part)
                except PdtilcError as err:
                    raise ConfigError(f"{section}: {err}") from err
        updated = replace(self, **given)
        try:
            _check_consistency(updated)
        except ConfigError as err:
            raise ConfigError(_name_overrides(str(err), given)) from err
        return updated


SECTIONS: dict[str, tuple[str, ...]] = {
    "robot": ("source", "locked_joints", "gravity"),
    "reference": ("type", "check_limits", *reference_config_keys()),
    "surface": ("Ts", "lam", "a", "b", "alpha", "t_delta", "eps"),
    "gains": tuple(PDTypeILC.config_keys),
    "law": ("type", *dict.fromkeys(k for cls in LAWS.values() for k in cls.config_keys), *LAWS),
    "run": ("trials", "duration", "dt", "seed", "engine"),
    "initial_state": ("mode", "position_fraction", "velocity_fraction", "spread", "states"),
    "disturbance": ("type", "amplitude", "omega", "offset", "nonrepetitive"),
    "output": ("dir", "html"),
    "controller": ("mode", "period", "check_stability"),
    "simulation": ("substeps",),
    "sensors": ("noise_q", "noise_v", "encoder_counts", "delay", "acceleration", "cutoff"),
    "actuators": ("torque_limit", "delay"),
    "plant": ("engine", "payload", "mass_scale", "friction", "damping", "armature", "model", "integrator", "servo"),
}
SERVO_KEYS = ("kp", "kd", "rate", "velocity_feedforward", "gravity", "torque_limit")
"""The keys of ``[plant.servo]`` (:class:`~pdtilc_pin.sim.servo.ServoSettings`)."""


def parse_config(doc: Mapping[str, Any], *, source_file: str | None = None) -> ExperimentConfig:
    """Validate a parsed TOML document."""
    unknown = sorted(set(doc) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}]; valid sections are: {', '.join(SECTIONS)}")
    # The [reference] keys come from the registry at parse time, so a type registered later is known too.
    sections = {**SECTIONS, "reference": ("type", "check_limits", *reference_config_keys())}
    s = {name: _Section(name, doc.get(name, {}), keys) for name, keys in sections.items()}
    robot = s["robot"]
    if not robot.has("source"):
        raise ConfigError(
            "robot.source is required: a shipped name ('two_link'), an example-robot-data name "
            "('ur5', 'panda', ...) or a path to a .urdf file"
        )
    locked: tuple[str, ...] | dict[str, float] | None = None
    if robot.has("locked_joints"):
        raw = robot.table["locked_joints"]
        if isinstance(raw, list) and all(isinstance(x, str) for x in raw):
            locked = tuple(raw)
        elif isinstance(raw, Mapping) and all(isinstance(v, Number) and not isinstance(v, bool) for v in raw.values()):
            locked = {str(k): float(v) for k, v in raw.items()}
        else:
            raise ConfigError(
                f"robot.locked_joints must be a list of joint names or a table name = position, got {raw!r}"
            )
    ref, sur, run, init, dist, out = (
        s[k] for k in ("reference", "surface", "run", "initial_state", "disturbance", "output")
    )
    law_type, law_params, law_path, law_tables = _parse_law(s["law"], s["gains"])
    seed = run.table.get("seed", 0)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigError(f"run.seed must be a non-negative integer, got {seed!r}")
    states = None
    if init.has("states"):
        raw = init.table["states"]
        if not isinstance(raw, list) or not raw or not all(isinstance(r, list) for r in raw):
            raise ConfigError(f"initial_state.states must be a list of [q..., v...] lists, got {raw!r}")
        states = tuple(_as_floats(r, "initial_state.states") for r in raw)
    t_delta = sur.number("t_delta", None, lo=0.0, lo_open=True)
    config = ExperimentConfig(
        robot=robot.string("source", None) or "",
        locked_joints=locked,
        gravity=robot.floats("gravity", length=3),
        reference_type=ref.string("type", "sinusoid", choices=reference_config_types()) or "sinusoid",
        reference_params=_reference_params(ref),
        check_limits=ref.boolean("check_limits", True),
        Ts=sur.number("Ts", None, lo=0.0, lo_open=True),
        lam=sur.number("lam", _SURFACE["lam"], lo=0.0, hi=1.0, lo_open=True, hi_open=True) or _SURFACE["lam"],
        a=sur.number("a", _SURFACE["a"], lo=0.0, lo_open=True) or _SURFACE["a"],
        b=sur.number("b", _SURFACE["b"], lo=0.0, lo_open=True) or _SURFACE["b"],
        alpha=sur.number("alpha", _SURFACE["alpha"], lo=0.0, lo_open=True) or _SURFACE["alpha"],
        t_delta=t_delta,
        eps=sur.number("eps", _SURFACE["eps"], lo=0.0),
        law_type=law_type,
        law_params=law_params,
        law_path=law_path,
        law_tables=law_tables,
        trials=run.integer("trials", 5) or 5,
        duration=run.number("duration", 10.0, lo=0.0, lo_open=True) or 10.0,
        dt=run.number("dt", 1e-3, lo=0.0, hi=0.1, lo_open=True) or 1e-3,
        seed=seed,
        engine=run.string("engine", ENGINES[0], choices=ENGINES) or ENGINES[0],
        initial_mode=init.string("mode", "auto", choices=("auto", "paper", "explicit")) or "auto",
        position_fraction=init.number("position_fraction", 0.1, lo=0.0, hi=1.0) or 0.0,
        velocity_fraction=init.number("velocity_fraction", 0.1, lo=0.0, hi=1.0) or 0.0,
        spread=init.number("spread", 10.0, lo=0.0, lo_open=True) or 10.0,
        initial_states=states,
        disturbance=dist.string("type", "none", choices=("none", "paper", "sinusoid")) or "none",
        disturbance_amplitude=dist.floats("amplitude"),
        disturbance_omega=dist.floats("omega"),
        disturbance_offset=dist.floats("offset"),
        out=_relative_to(out.string("dir", None), source_file),
        html=out.boolean("html", False),
        source_file=source_file,
    )
    config = replace(config, **_parse_digital(s, source_file))
    _check_consistency(config)
    return config


def _reference_params(ref: _Section) -> dict[str, Any]:
    """The ``[reference]`` keys of its ``type``, checked by that type (the registry's ``parse_params``)."""
    kind = ref.string("type", "sinusoid", choices=reference_config_types()) or "sinusoid"
    table = {k: v for k, v in ref.table.items() if k not in ("type", "check_limits")}
    params: dict[str, Any] = reference_class(kind).parse_params(table, ref.name)
    return params


def _parse_digital(s: dict[str, _Section], source_file: str | None) -> dict[str, Any]:
    """[controller], [simulation], [sensors], [actuators], [plant] and disturbance.nonrepetitive: typed sections."""
    ctl, sim, sen, act, plant, dist = (
        s[k] for k in ("controller", "simulation", "sensors", "actuators", "plant", "disturbance")
    )
    period = ctl.number("period", _DIGITAL.period, lo=0.0, hi=0.1, lo_open=True)
    assert period is not None
    limit: tuple[float, ...] | str | None = None
    if act.has("torque_limit"):
        raw = act.table["torque_limit"]
        if raw == "none":
            limit = "none"
        else:
            limit = act.floats("torque_limit")
            if limit is not None and min(limit) <= 0:
                raise ConfigError(f"actuators.torque_limit must be > 0 [N·m] (or 'none'), got {raw!r}")
    cutoff = sen.number("cutoff", _DIGITAL.cutoff, lo=0.0, lo_open=True, hi=0.5 / period, hi_open=True)
    digital = DigitalSettings(
        period=period,
        substeps=sim.integer("substeps", _DIGITAL.substeps, lo=1) or _DIGITAL.substeps,
        noise_q=sen.number("noise_q", _DIGITAL.noise_q, lo=0.0) or 0.0,
        noise_v=sen.number("noise_v", _DIGITAL.noise_v, lo=0.0) or 0.0,
        encoder_counts=sen.integer("encoder_counts", _DIGITAL.encoder_counts, lo=0) or 0,
        sensor_delay=sen.integer("delay", _DIGITAL.sensor_delay, lo=0) or 0,
        acceleration=sen.string("acceleration", _DIGITAL.acceleration, choices=ACCELERATION_ESTIMATES)
        or _DIGITAL.acceleration,
        cutoff=cutoff if cutoff is not None else _DIGITAL.cutoff,
        actuator_delay=act.integer("delay", _DIGITAL.actuator_delay, lo=0) or 0,
        nonrepetitive=dist.number("nonrepetitive", _DIGITAL.nonrepetitive, lo=0.0) or 0.0,
        check_stability=ctl.boolean("check_stability", _DIGITAL.check_stability),
    )
    return {
        "mode": ctl.string("mode", MODES[0], choices=MODES),
        "digital_settings": digital,
        "torque_limit": limit,
        "plant": _parse_plant(plant, source_file),
    }


def _parse_plant(plant: _Section, source_file: str | None) -> PlantSettings:
    """[plant]: which engine and how the plant differs from the controller's model."""
    per_joint = {k: plant.floats(k) for k in ("friction", "damping", "armature")}
    for key, values in per_joint.items():
        if values is not None and min(values) < 0:
            raise ConfigError(f"plant.{key} must be >= 0 (one number, or one per joint), got {plant.table[key]!r}")
    servo = _parse_servo(plant.table["servo"]) if plant.has("servo") else None
    try:
        return PlantSettings(
            servo=servo,
            engine=plant.string("engine", _PLANT.engine, choices=PLANT_ENGINES) or _PLANT.engine,
            payload=plant.number("payload", _PLANT.payload, lo=0.0) or 0.0,
            mass_scale=plant.number("mass_scale", _PLANT.mass_scale, lo=0.0, lo_open=True) or _PLANT.mass_scale,
            **{k: (v[0] if len(v) == 1 else v) for k, v in per_joint.items() if v is not None},  # type: ignore[arg-type]
            model=_relative_to(plant.string("model", None), source_file),
            integrator=plant.string("integrator", _PLANT.integrator, choices=MUJOCO_INTEGRATORS) or _PLANT.integrator,
        )
    except PdtilcError as err:
        raise ConfigError(f"[plant]: {err}") from err


def _parse_servo(raw: object) -> ServoSettings:
    """[plant.servo]: the robot's own joint servo (the position interface's plant)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"plant.servo must be a table ([plant.servo] with {', '.join(SERVO_KEYS)}), got {raw!r}")
    sec = _Section("plant.servo", raw, SERVO_KEYS)
    for key in ("kp", "kd"):
        if not sec.has(key):
            raise ConfigError(f"plant.servo.{key} is required (a number or one per joint)")
    gains = {k: sec.floats(k) for k in ("kp", "kd", "torque_limit")}
    flags = {}
    for key in ("velocity_feedforward", "gravity"):
        if sec.has(key):
            if not isinstance(raw[key], bool):
                raise ConfigError(f"plant.servo.{key} must be true or false, got {raw[key]!r}")
            flags[key] = raw[key]
    try:
        return ServoSettings(
            **{k: (v[0] if len(v) == 1 else tuple(v)) for k, v in gains.items() if v is not None},  # type: ignore[arg-type]
            rate=sec.number("rate", 500.0, lo=0.0) or 500.0,
            **flags,
        )
    except PdtilcError as err:
        raise ConfigError(f"[plant.servo]: {err}") from err


def _check_consistency(c: ExperimentConfig) -> None:
    """Rules that involve several keys."""
    if c.Ts is not None and not c.Ts < c.duration:
        raise ConfigError(f"surface.Ts = {c.Ts!r} s must be shorter than run.duration = {c.duration!r} s")
    if c.initial_mode == "explicit" and c.initial_states is None:
        raise ConfigError("initial_state.mode = 'explicit' needs initial_state.states (one [q..., v...] per trial)")
    if c.initial_states is not None and c.initial_mode != "explicit":
        raise ConfigError("initial_state.states is given, so initial_state.mode must be 'explicit'")
    if c.initial_states is not None and len(c.initial_states) != c.trials:
        raise ConfigError(
            f"initial_state.states has {len(c.initial_states)} rows; run.trials = {c.trials} needs one per trial"
        )
    if c.law_path == "gains" and c.law_type != PDTypeILC.name:
        raise ConfigError(f"[gains] holds the paper law's gains; law.type = {c.law_type!r} takes its own in [law]")
    if c.disturbance == "sinusoid" and c.disturbance_amplitude is None:
        raise ConfigError("disturbance.type = 'sinusoid' needs disturbance.amplitude [N·m]")
    steps = c.duration / c.dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ConfigError(f"run.duration = {c.duration!r} s must be a whole number of run.dt = {c.dt!r} s steps")
    periods = c.duration / c.step
    if c.mode == "digital" and abs(periods - round(periods)) > 1e-9 * max(1.0, periods):
        raise ConfigError(
            f"run.duration = {c.duration!r} s must be a whole number of controller.period = {c.period!r} s"
        )
    _check_memory(c, int(round(steps)))


def _check_memory(c: ExperimentConfig, steps: int) -> None:
    """Refuse a run whose trials cannot fit in memory, before the robot is even loaded (n ≥ 1 joint)."""
    n = len(c.initial_states[0]) // 2 if c.initial_states else 1
    try:
        check_run_memory(c.trials, steps, max(n, 1), what="run.trials × run.duration / run.dt")
    except MemoryLimitError as err:
        raise ConfigError(str(err)) from err


# Command-line overrides and the config keys whose rules they follow.
_OVERRIDE_KEYS = {"trials": "run.trials", "duration": "run.duration", "dt": "run.dt", "seed": "run.seed"}


def _name_overrides(message: str, given: Mapping[str, Any]) -> str:
    """A rule broken by a command-line value names the option, not the file's key (docs/conventions.md).

    ``surface.Ts = 8.0 s must be shorter than run.duration = 5.0 s`` from ``--duration 5`` reads
    ``… shorter than --duration 5.0 s (the command line's value for run.duration)``.
    """
    named = []
    for key, path in _OVERRIDE_KEYS.items():
        if key in given and f"{path} = " in message:
            message = message.replace(f"{path} = ", f"--{key} ")
            named.append(f"--{key} is the command line's value for {path}")
    return f"{message} ({'; '.join(named)})" if named else message


def _check_overrides(given: Mapping[str, Any]) -> None:
    """Command-line values (``--trials``, ``--duration``, ``--seed``) obey the rules of their config keys."""
    for key, path in _OVERRIDE_KEYS.items():
        if key not in given:
            continue
        value = given[key]
        run = _Section("run", {key: value}, SECTIONS["run"])
        try:
            if key == "trials":
                run.integer("trials", None)
            elif key == "duration":
                run.number("duration", None, lo=0.0, lo_open=True)
            elif key == "dt":
                run.number("dt", None, lo=0.0, hi=0.1, lo_open=True)
            elif isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{path} must be a non-negative integer, got {value!r}")
        except ConfigError as err:
            raise ConfigError(f"--{key} {value!r}: {err}") from err


def _law_value(section: _Section, key: str, spec: ParamSpec) -> Any:
    """One law parameter, type-checked as its spec says (ranges against the robot come later)."""
    if spec.kind == "gain":
        return section.matrix(key)
    if spec.kind == "integer":
        value = section.integer(key, None, lo=int(spec.lo))
        if value is not None and value > spec.hi:
            raise ConfigError(f"{section.path(key)} must be an integer in [{spec.lo:g}, {spec.hi:g}], got {value!r}")
        return value
    return section.number(key, None, lo=spec.lo, hi=spec.hi if math.isfinite(spec.hi) else None, lo_open=spec.lo_open)


def _law_params(section: _Section, keys: dict[str, ParamSpec], name: str) -> dict[str, Any]:
    unknown = sorted(k for k in section.table if k not in keys and k != "type" and k not in LAWS)
    if unknown:
        raise ConfigError(
            f"unknown key {section.path(unknown[0])} for law {name!r}; its keys are: {', '.join(keys) or '(none)'}"
        )
    params = {k: _law_value(section, k, spec) for k, spec in keys.items() if section.has(k)}
    LAWS[name].check_params(params, section.name)
    return params


def _parse_law(law: _Section, gains: _Section) -> tuple[str, dict[str, Any], str, dict[str, dict[str, Any]]]:
    """([law] type, its parameters, the section they came from, per-law tables [law.<name>])."""
    name = law.string("type", PDTypeILC.name) or PDTypeILC.name
    cls = get_law(name, path=law.path("type"))
    tables: dict[str, dict[str, Any]] = {}
    for other in LAWS:
        if law.has(other):
            sub = _Section(law.path(other), law.table[other], ("type", *LAWS[other].config_keys))
            tables[other] = _law_params(sub, LAWS[other].config_keys, other)
    params = _law_params(law, cls.config_keys, name)
    if gains.table:
        if params or name != PDTypeILC.name:
            raise ConfigError(
                "[gains] is the legacy place of the paper law's gains; give them in [law] (type = 'paper') "
                f"or in [gains], not both (law.type = {name!r})"
            )
        return name, _law_params(gains, PDTypeILC.config_keys, PDTypeILC.name), "gains", tables
    if name in tables:
        if params:
            raise ConfigError(f"law {name!r} has parameters both in [law] and in [law.{name}]: keep one")
        params = tables[name]
    return name, params, "law", tables


def _relative_to(path: str | None, source_file: str | None) -> str | None:
    """A relative path of a config file, resolved against the file's folder (as robot.source is)."""
    if path is None or source_file is None or Path(path).is_absolute():
        return path
    return os.path.normpath(Path(source_file).parent / path)  # "examples/../results/x" reads "results/x"


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate a TOML config file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {str(path)!r}")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path} is not a UTF-8 text file (TOML is UTF-8): {err}") from err
    except OSError as err:
        raise ConfigError(f"cannot read config file {str(path)!r}: {err}") from err
    return parse_config(doc, source_file=str(path))


def shipped_configs() -> dict[str, Path]:
    """Shipped experiment configs: name → TOML path (``paper``, ``paper_case2``)."""
    folder = Path(__file__).resolve().parent / "configs"
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}
