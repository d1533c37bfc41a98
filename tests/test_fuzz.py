"""Property-based tests: mutated configs and URDFs give a valid result or a PdtilcError, never another exception.

Runs are short (1–2 trials of at most 0.3 s) and the example counts modest, so the suite stays fast;
``--hypothesis-seed`` reproduces a failure and ``PDTILC_FUZZ_EXAMPLES`` sets the number of examples.
"""

from __future__ import annotations

import copy
import math
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree

import pdtilc_pin as p
from pdtilc_pin.app.config import SECTIONS, load_config, parse_config
from pdtilc_pin.app.experiment import build_experiment, run_experiment
from pdtilc_pin.resources import shipped_urdf
from pdtilc_pin.results import ILCResult

# PDTILC_FUZZ_EXAMPLES=500 for a longer hunt than the default run.
FUZZ = settings(
    max_examples=int(os.environ.get("PDTILC_FUZZ_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
BASE_DOC: dict[str, Any] = {"robot": {"source": "two_link"}, "run": {"trials": 1, "duration": 0.2}}
MAX_STEPS = 600  # trials × duration / dt beyond which a fuzzed config is only built, not run
TWO_LINK_XML = shipped_urdf("two_link").read_text()

values = st.one_of(
    st.integers(-3, 6),
    st.integers(-(2**62), 2**62),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0.01, 2.0),
    st.floats(1e-9, 1e-3),
    st.booleans(),
    st.text(max_size=6),
    st.sampled_from(["two_link", "paper", "sinusoid", "explicit", "auto", "python", "compiled", "panda"]),
    st.lists(st.floats(-3.0, 3.0), max_size=4),
    st.lists(st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=4), max_size=3),
    st.dictionaries(st.text(max_size=4), st.floats(-1, 1), max_size=2),
)
keys = st.sampled_from([(section, key) for section, names in SECTIONS.items() for key in names])
edits = st.one_of(
    st.tuples(st.just("set"), keys, values),
    st.tuples(st.just("delete"), keys, st.none()),
    st.tuples(st.just("unknown"), keys, values),
    st.tuples(st.just("section"), keys, values),
)


def _apply(doc: dict[str, Any], edit: tuple[str, tuple[str, str], Any]) -> None:
    op, (section, key), value = edit
    if op == "section":
        doc[section] = value  # a section that is not a table
        return
    if not isinstance(doc.get(section), dict):
        doc[section] = {}
    table = doc[section]
    if op == "set":
        table[key] = value
    elif op == "delete":
        table.pop(key, None)
    else:
        table[key + "_typo"] = value


def _run_or_build(config: p.PdtilcError | Any) -> None:
    steps = config.trials * config.duration / config.dt
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", p.PdtilcWarning)
        if steps <= MAX_STEPS and config.trials <= 2:
            _, result = run_experiment(config, progress=None)
            assert len(result) == config.trials
            assert all(np.all(np.isfinite(trial.q)) for trial in result.trials)
        else:
            build_experiment(config)


@FUZZ
@given(st.lists(edits, min_size=1, max_size=4))
def test_mutated_configs_give_a_result_or_a_pdtilc_error(changes):
    doc = copy.deepcopy(BASE_DOC)
    for edit in changes:
        _apply(doc, edit)
    try:
        config = parse_config(doc)
        _run_or_build(config)
    except p.PdtilcError:
        pass


# -- URDFs --------------------------------------------------------------------------------------------------------

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-20.0, 20.0).map(repr),
    st.sampled_from(["0", "-1", "1e-12", "1e300", "abc", ""]),
)
LINKS = ["link1", "link2"]
JOINTS = ["joint1", "joint2"]
urdf_edits = st.one_of(
    st.tuples(st.just("drop-inertial"), st.sampled_from(LINKS), st.none()),
    st.tuples(st.just("mass"), st.sampled_from(LINKS), numbers),
    st.tuples(
        st.just("inertia"), st.sampled_from(LINKS), st.tuples(st.sampled_from(["ixx", "iyy", "izz", "ixy"]), numbers)
    ),
    st.tuples(
        st.just("limit"),
        st.sampled_from(JOINTS),
        st.tuples(st.sampled_from(["lower", "upper", "effort", "velocity"]), numbers),
    ),
    st.tuples(st.just("drop-limit"), st.sampled_from(JOINTS), st.none()),
    st.tuples(
        st.just("type"),
        st.sampled_from(JOINTS),
        st.sampled_from(["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "bogus"]),
    ),
    st.tuples(st.just("mimic"), st.sampled_from(JOINTS), st.sampled_from(["joint1", "joint2", "nope"])),
    st.tuples(st.just("axis"), st.sampled_from(JOINTS), st.sampled_from(["0 0 0", "1 0 0", "0 0 1", "nan 0 0", "1 2"])),
    st.tuples(st.just("origin"), st.sampled_from(JOINTS), numbers),
    st.tuples(st.just("drop-joint"), st.sampled_from(JOINTS), st.none()),
)


def _mutate(xml: str, changes: list[tuple[str, str, Any]]) -> str:
    root = etree.fromstring(xml.encode("utf-8"))
    for op, name, value in changes:
        element = root.find(f"link[@name='{name}']") if name in LINKS else root.find(f"joint[@name='{name}']")
        if element is None:
            continue
        inertial = element.find("inertial")
        if op == "drop-inertial" and inertial is not None:
            element.remove(inertial)
        elif op == "mass" and inertial is not None:
            inertial.find("mass").set("value", value)
        elif op == "inertia" and inertial is not None:
            inertial.find("inertia").set(*value)
        elif op == "limit":
            limit = element.find("limit")
            if limit is None:
                limit = etree.SubElement(element, "limit")
            limit.set(*value)
        elif op == "drop-limit" and element.find("limit") is not None:
            element.remove(element.find("limit"))
        elif op == "type":
            element.set("type", value)
        elif op == "mimic":
            etree.SubElement(element, "mimic").set("joint", value)
        elif op == "axis":
            element.find("axis").set("xyz", value)
        elif op == "origin":
            element.find("origin").set("xyz", f"{value} 0 0")
        elif op == "drop-joint":
            root.remove(element)
    return etree.tostring(root, encoding="unicode")


@FUZZ
@given(st.lists(urdf_edits, min_size=1, max_size=3))
def test_mutated_urdfs_give_a_result_or_a_pdtilc_error(changes):
    xml = _mutate(TWO_LINK_XML, changes)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "arm.urdf"
        path.write_text(xml)
        doc = {"robot": {"source": str(path)}, "run": {"trials": 1, "duration": 0.2}}
        try:
            config = parse_config(doc)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", p.PdtilcWarning)
                _, result = run_experiment(config, progress=None)
        except p.PdtilcError:
            return
    trial = result.trials[0]
    assert all(np.all(np.isfinite(getattr(trial, name))) for name in ("q", "v", "u"))
    assert math.isfinite(result.metrics[0].mae_after_ts[0])


# -- config files and saved results, byte by byte -----------------------------------------------------------------


@FUZZ
@given(st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda s: s.encode("utf-8"))))
def test_any_config_file_gives_a_config_or_a_config_error(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "exp.toml"
        path.write_bytes(data)
        try:
            load_config(path)
        except p.ConfigError:
            pass


@pytest.fixture(scope="module")
def saved_bytes() -> dict[str, bytes]:
    result = p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.02),
        p.PDTypeILC.paper(),
        trials=2,
        duration=0.05,
        seed=0,
    )
    with tempfile.TemporaryDirectory() as folder:
        saved = result.save(Path(folder) / "run")
        return {name: (saved / name).read_bytes() for name in ("trials.npz", "metrics.json")}


@FUZZ
@given(
    name=st.sampled_from(["trials.npz", "metrics.json"]),
    cut=st.one_of(st.none(), st.integers(0, 40_000)),
    flips=st.lists(st.tuples(st.integers(0, 40_000), st.integers(0, 255)), max_size=4),
)
def test_a_damaged_saved_result_loads_whole_or_is_a_result_format_error(saved_bytes, name, cut, flips):
    data = bytearray(saved_bytes[name])
    for at, byte in flips:
        data[at % len(data)] = byte
    if cut is not None:
        data = data[: cut % (len(data) + 1)]
    with tempfile.TemporaryDirectory() as folder:
        run = Path(folder) / "run"
        run.mkdir()
        for other, content in saved_bytes.items():
            (run / other).write_bytes(bytes(data) if other == name else content)
        try:
            loaded = ILCResult.load(run)
        except p.ResultFormatError:
            return
    assert len(loaded) == 2 and all(np.all(np.isfinite(t.q)) for t in loaded.trials)
