"""Experiment configuration files (TOML): validated, with defaults for any arm.

Only ``[robot] source`` is required. Every key is checked: an unknown key, a wrong
type or an out-of-range value raises :class:`~pdtilc_pin.exceptions.ConfigError` with
the key's path (``run.trials``) and what is allowed. Example::

    [robot]
    source = "panda"                  # shipped name, example-robot-data name or URDF path

    [run]
    trials = 5
    duration = 10.0                   # [s]

See ``src/pdtilc_pin/app/configs/paper.toml`` for every key.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..exceptions import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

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
    reference_preset: str = "auto"
    amplitude: tuple[float, ...] | None = None
    omega: tuple[float, ...] | None = None
    phase: tuple[float, ...] | None = None
    offset: tuple[float, ...] | None = None
    amplitude_fraction: float = 0.15
    speed_fraction: float = 0.25
    Ts: float | None = None
    lam: float = 0.5
    a: float = 1.4
    b: float = 1.0
    alpha: float = 100.0
    t_delta: float | None = None
    eps: float | None = None  # None: tied to dt (PredefinedTimeSurface.step_eps)
    H1: Any = None
    H2: Any = None
    margin: float = 25.0
    rate: float = 2.0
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

    def robot_source(self) -> str:
        """The robot source, with a relative URDF path resolved against the config file."""
        if self.source_file and (self.robot.endswith((".urdf", ".xml")) or "/" in self.robot):
            path = Path(self.robot)
            if not path.is_absolute():
                return str(Path(self.source_file).parent / path)
        return self.robot

    def output_dir(self) -> Path:
        """Where results go: ``[output] dir`` or ``results/<robot name>``."""
        return Path(self.out) if self.out else Path("results") / Path(self.robot).stem

    def with_overrides(self, **changes: Any) -> ExperimentConfig:
        """A copy with command-line overrides (None values are ignored), re-validated."""
        from dataclasses import replace

        updated = replace(self, **{k: v for k, v in changes.items() if v is not None})
        _check_consistency(updated)
        return updated


SECTIONS: dict[str, tuple[str, ...]] = {
    "robot": ("source", "locked_joints", "gravity"),
    "reference": ("preset", "amplitude", "omega", "phase", "offset", "amplitude_fraction", "speed_fraction"),
    "surface": ("Ts", "lam", "a", "b", "alpha", "t_delta", "eps"),
    "gains": ("H1", "H2", "margin", "rate"),
    "run": ("trials", "duration", "dt", "seed", "engine"),
    "initial_state": ("mode", "position_fraction", "velocity_fraction", "spread", "states"),
    "disturbance": ("type", "amplitude", "omega", "offset"),
    "output": ("dir", "html"),
}


def parse_config(doc: Mapping[str, Any], *, source_file: str | None = None) -> ExperimentConfig:
    """Validate a parsed TOML document."""
    unknown = sorted(set(doc) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}]; valid sections are: {', '.join(SECTIONS)}")
    s = {name: _Section(name, doc.get(name, {}), keys) for name, keys in SECTIONS.items()}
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
    ref, sur, gains, run, init, dist, out = (
        s[k] for k in ("reference", "surface", "gains", "run", "initial_state", "disturbance", "output")
    )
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
        reference_preset=ref.string("preset", "auto", choices=("auto", "paper")) or "auto",
        amplitude=ref.floats("amplitude"),
        omega=ref.floats("omega"),
        phase=ref.floats("phase"),
        offset=ref.floats("offset"),
        amplitude_fraction=ref.number("amplitude_fraction", 0.15, lo=0.0, hi=0.5, lo_open=True) or 0.15,
        speed_fraction=ref.number("speed_fraction", 0.25, lo=0.0, hi=1.0, lo_open=True) or 0.25,
        Ts=sur.number("Ts", None, lo=0.0, lo_open=True),
        lam=sur.number("lam", 0.5, lo=0.0, hi=1.0, lo_open=True, hi_open=True) or 0.5,
        a=sur.number("a", 1.4, lo=0.0, lo_open=True) or 1.4,
        b=sur.number("b", 1.0, lo=0.0, lo_open=True) or 1.0,
        alpha=sur.number("alpha", 100.0, lo=0.0, lo_open=True) or 100.0,
        t_delta=t_delta,
        eps=sur.number("eps", None, lo=0.0),
        H1=gains.matrix("H1"),
        H2=gains.matrix("H2"),
        margin=gains.number("margin", 25.0, lo=0.5, lo_open=True) or 25.0,
        rate=gains.number("rate", 2.0, lo=0.0, lo_open=True) or 2.0,
        trials=run.integer("trials", 5) or 5,
        duration=run.number("duration", 10.0, lo=0.0, lo_open=True) or 10.0,
        dt=run.number("dt", 1e-3, lo=0.0, hi=0.1, lo_open=True) or 1e-3,
        seed=seed,
        engine=run.string("engine", "auto", choices=("auto", "compiled", "python")) or "auto",
        initial_mode=init.string("mode", "auto", choices=("auto", "paper", "explicit")) or "auto",
        position_fraction=init.number("position_fraction", 0.1, lo=0.0, hi=1.0) or 0.0,
        velocity_fraction=init.number("velocity_fraction", 0.1, lo=0.0, hi=1.0) or 0.0,
        spread=init.number("spread", 10.0, lo=0.0, lo_open=True) or 10.0,
        initial_states=states,
        disturbance=dist.string("type", "none", choices=("none", "paper", "sinusoid")) or "none",
        disturbance_amplitude=dist.floats("amplitude"),
        disturbance_omega=dist.floats("omega"),
        disturbance_offset=dist.floats("offset"),
        out=out.string("dir", None),
        html=out.boolean("html", False),
        source_file=source_file,
    )
    _check_consistency(config)
    return config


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
    if (c.H1 is None) != (c.H2 is None):
        raise ConfigError("gains.H1 and gains.H2 go together: give both, or neither to derive them")
    if c.disturbance == "sinusoid" and c.disturbance_amplitude is None:
        raise ConfigError("disturbance.type = 'sinusoid' needs disturbance.amplitude [N·m]")
    steps = c.duration / c.dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ConfigError(f"run.duration = {c.duration!r} s must be a whole number of run.dt = {c.dt!r} s steps")


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate a TOML config file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {str(path)!r}")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from err
    return parse_config(doc, source_file=str(path))


def shipped_configs() -> dict[str, Path]:
    """Shipped experiment configs: name → TOML path (``paper``, ``paper_case2``)."""
    folder = Path(__file__).resolve().parent / "configs"
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}
