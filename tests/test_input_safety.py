"""Bad input refused before it costs anything (issue 20, findings 7–10): URDF numbers, memory bombs, gains, units.

Each test fails on the code before the fix: a URDF value read as 0, an npz header that allocates what
it declares, a sweep that expands without limit, H2 = 1e300 accepted, degrees read as radians in
silence, and UnicodeDecodeError / ValueError / AttributeError tracebacks instead of exit 2.
"""

from __future__ import annotations

import io
import math
import re
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.app.cli import main
from pdtilc_pin.app.sweep import MAX_RUNS, load_sweep, parse_sweep, scheduler_address
from pdtilc_pin.exceptions import (
    ConfigError,
    ParameterError,
    PdtilcError,
    PdtilcWarning,
    ResultFormatError,
    ShapeError,
    URDFParseError,
)
from pdtilc_pin.references.csv_file import CsvReference
from pdtilc_pin.references.waypoints import WaypointReference
from pdtilc_pin.resources import shipped_urdf
from pdtilc_pin.results import ILCResult
from saved_runs import as_format_1, replace_member

ROOT = Path(__file__).resolve().parents[1]
TWO_LINK_XML = shipped_urdf("two_link").read_text(encoding="utf-8")


# -- 7. a URDF number that does not parse is refused, never read as 0 ---------------------------------------------

# (the text to replace in the shipped two_link URDF, its replacement, what the message must name)
BAD_NUMBERS = {
    "inertia-letter-O": ('iyy="0.83"', 'iyy="O.83"', ["link 'link1'", "<inertial><inertia>", "iyy='O.83'"]),
    "mass-word": ('<mass value="5.0"/>', '<mass value="five"/>', ["link 'link2'", "<mass>", "value='five'"]),
    "inertial-origin": (
        '<origin xyz="0.25 0.0 0.0" rpy="0.0 0.0 0.0"/>\n      <mass',
        '<origin xyz="0.25 0.0 O" rpy="0.0 0.0 0.0"/>\n      <mass',
        ["link 'link2'", "<inertial><origin>", "xyz='0.25 0.0 O'"],
    ),
    "joint-origin-rpy": (
        '<origin xyz="1.0 0.0 0.0" rpy="0.0 0.0 0.0"/>',
        '<origin xyz="1.0 0.0 0.0" rpy="0.0 0.0"/>',
        ["joint 'joint2'", "<origin>", "rpy='0.0 0.0'", "2 value(s) where 3 are expected"],
    ),
    "axis": (
        '<axis xyz="0.0 -1.0 0.0"/>\n    <limit',
        '<axis xyz="0.0 -l.0 0.0"/>\n    <limit',
        ["joint 'joint1'", "<axis>", "'-l.0' is not a number"],
    ),
    "limit-effort": ('effort="10000.0"', 'effort="1e4,0"', ["joint 'joint1'", "<limit>", "effort='1e4,0'"]),
    "limit-overflow": ('lower="-12.566370614359172"', 'lower="-1e999"', ["joint 'joint1'", "lower", "overflows"]),
}


def _two_link_with(tmp_path: Path, old: str, new: str) -> Path:
    assert old in TWO_LINK_XML
    path = tmp_path / "two_link_arm.urdf"
    path.write_text(TWO_LINK_XML.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize("case", sorted(BAD_NUMBERS))
def test_a_urdf_number_that_does_not_parse_is_refused_naming_file_element_and_text(tmp_path, case):
    old, new, phrases = BAD_NUMBERS[case]
    path = _two_link_with(tmp_path, old, new)
    with pytest.raises(URDFParseError) as info:
        p.load_robot(path)
    msg = str(info.value)
    assert str(path) in msg and re.search(r"line \d+", msg)
    for phrase in phrases:
        assert phrase in msg, (phrase, msg)


def test_joint_dynamics_attributes_are_checked_too(tmp_path):
    path = _two_link_with(
        tmp_path,
        '<axis xyz="0.0 -1.0 0.0"/>\n    <limit',
        '<axis xyz="0.0 -1.0 0.0"/>\n    <dynamics damping="0.1" friction="O"/>\n    <limit',
    )
    with pytest.raises(URDFParseError, match=r"joint 'joint1' <dynamics> friction='O'"):
        p.load_robot(path)


def test_valid_number_spellings_still_load_with_the_same_inertia(tmp_path):
    """1e-3 notation, a leading '.', '+' and extra spaces are numbers: M(q) is the shipped arm's."""
    text = (
        TWO_LINK_XML.replace('iyy="0.83"', 'iyy="8.3e-1"')
        .replace('<mass value="5.0"/>', '<mass value="+5."/>')
        .replace('ixx="0.003"', 'ixx=".003"')
        .replace('<axis xyz="0.0 -1.0 0.0"/>', '<axis xyz="  0.0   -1.0 0.0 "/>')
    )
    path = tmp_path / "spelled.urdf"
    path.write_text(text, encoding="utf-8")
    q = np.array([0.3, -0.7])
    np.testing.assert_array_equal(p.load_robot(path).mass_matrix(q), p.load_robot("two_link").mass_matrix(q))
    # Closed form: M11 = iyy1 + iyy2 + m1·c1² + m2·(l1² + c2² + 2·l1·c2·cos q2); with iyy1 read as 0 it is 0.83 less.
    m11 = 0.83 + 0.3 + 10.0 * 0.5**2 + 5.0 * (1.0 + 0.25**2 + 2 * 0.25 * math.cos(q[1]))
    assert p.load_robot(path).mass_matrix(q)[0, 0] == pytest.approx(m11, rel=1e-12)


def test_the_urdf_check_reaches_the_cli_as_exit_2(tmp_path, capsys):
    urdf = _two_link_with(tmp_path, 'iyy="0.83"', 'iyy="O.83"')
    config = tmp_path / "run.toml"
    config.write_text(f'[robot]\nsource = "{urdf}"\n[run]\ntrials = 1\nduration = 0.1\n', encoding="utf-8")
    assert main(["run", str(config), "--out", str(tmp_path / "out")]) == 2
    assert "iyy='O.83'" in capsys.readouterr().err


# -- 8. memory bombs: npz headers first, sizes bounded by the metadata, nesting, sweep size ------------------------


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    result = p.run_ilc(
        p.load_robot("two_link"),
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.05),
        p.PDTypeILC.paper(),
        trials=2,
        duration=0.1,
        seed=0,
    )
    return result.save(tmp_path_factory.mktemp("saved") / "run")


def _copy(saved: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    out.mkdir()
    for f in saved.iterdir():
        (out / f.name).write_bytes(f.read_bytes())
    return as_format_1(out)  # these tests poke raw float64 members (format 1, still read)


def _npy_header(shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buf.getvalue()


def test_a_small_compressed_npz_that_decompresses_to_much_more_is_refused_before_reading(saved, tmp_path):
    """A 200 MB zero array deflates to ~0.2 MB; the load must refuse it by its header, not allocate it."""
    folder = _copy(saved, tmp_path)
    replace_member(folder, "trial1_q", array=np.zeros((2_500_000, 10)))
    assert (folder / "trials.npz").stat().st_size < 2_000_000
    tracemalloc.start()
    try:
        with pytest.raises(ResultFormatError, match=r"trial1_q' has shape \(2500000, 10\); \(101, 2\) is expected"):
            ILCResult.load(folder)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, f"{peak / 1e6:.0f} MB traced while refusing a 200 MB member"


def test_an_npy_header_declaring_1e11_samples_is_a_format_error_not_memory_error(saved, tmp_path):
    folder = _copy(saved, tmp_path)
    replace_member(folder, "trial2_u", _npy_header((10**11, 2)) + b"\0" * 64)
    with pytest.raises(ResultFormatError, match=r"trial2_u' has shape \(100000000000, 2\)"):
        ILCResult.load(folder)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"not an npy array at all " * 4, r"is not a \.npy array"),
        (_npy_header((101, 2)) + b"\0" * 800, r"holds \d+ bytes; its header says \d+"),  # padded: 800 of 1616
    ],
)
def test_members_that_are_not_what_their_header_says_are_refused(saved, tmp_path, data, message):
    folder = _copy(saved, tmp_path)
    replace_member(folder, "trial1_v", data)
    with pytest.raises(ResultFormatError, match=message):
        ILCResult.load(folder)


def test_metadata_describing_more_than_the_memory_limit_is_refused_before_any_array(saved, tmp_path, monkeypatch):
    """2 trials × 101 samples × 2 joints is 24 KiB of arrays: above a 1 KiB limit, refused with the numbers."""
    monkeypatch.setenv("PDTILC_MEMORY_LIMIT_GB", str(1024 / 2**30))
    folder = _copy(saved, tmp_path)
    (folder / "trials.npz").unlink()  # never opened: the size check comes first
    with pytest.raises(ResultFormatError, match=r"2 trials × 101 samples × 2 joints, .* above the memory limit"):
        ILCResult.load(folder)
    monkeypatch.delenv("PDTILC_MEMORY_LIMIT_GB")
    assert len(ILCResult.load(saved)) == 2


def test_a_deeply_nested_metrics_json_is_a_format_error_not_recursion_error(saved, tmp_path):
    folder = _copy(saved, tmp_path)
    (folder / "metrics.json").write_text("[" * 200_000 + "]" * 200_000, encoding="utf-8")
    with pytest.raises(ResultFormatError, match="nests arrays or objects deeper"):
        ILCResult.load(folder)


TINY_BASE = {"robot": {"source": "two_link"}, "run": {"trials": 1, "duration": 0.1}}


def test_a_sweep_with_more_seeds_than_the_limit_is_refused_before_expansion():
    with pytest.raises(ConfigError, match=rf"seeds = 1000000000 is above the {MAX_RUNS} runs"):
        parse_sweep({"base": TINY_BASE, "seeds": 10**9})
    seeds = MAX_RUNS // 2 + 1  # × 2 points: 2 runs over the limit
    with pytest.raises(ConfigError, match=rf"expands to {MAX_RUNS + 2} runs .* above the limit of {MAX_RUNS}"):
        parse_sweep({"base": TINY_BASE, "seeds": seeds, "axes": {"surface.lam": [0.4, 0.6]}})


def test_a_linspace_or_sample_count_above_the_limit_is_refused_before_drawing():
    for form in ({"linspace": [0.1, 0.9], "samples": 10**9}, {"uniform": [0.1, 0.9], "samples": 10**9}):
        doc = {"base": TINY_BASE, "combine": "zip", "axes": {"surface.lam": form, "surface.a": [1.4]}}
        with pytest.raises(ConfigError, match=rf"samples = 1000000000 is above the {MAX_RUNS} runs"):
            parse_sweep(doc)


def test_a_grid_whose_product_exceeds_the_limit_is_refused_by_its_count():
    """50 × 50 × 50 points: counted (125000) before one point is built or validated."""
    axes = {f"surface.{k}": [float(i) for i in range(1, 51)] for k in ("lam", "a", "not_a_key")}
    with pytest.raises(ConfigError, match=r"expands to 125000 runs \(50 \(surface.lam\) × 50 .* × 1 seeds\)"):
        parse_sweep({"base": TINY_BASE, "axes": axes})


def test_readme_states_the_sweep_run_limit():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert f"{MAX_RUNS:,}".replace(",", " ") + " runs" in text


# -- 9. gains a float trial cannot carry; degrees read as radians -------------------------------------------------


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda huge: p.PDTypeILC(H1=[1500.0, 800.0], H2=huge), "H2"),
        (lambda huge: p.PDFeedback(Kp=huge, Kd=[1.0, 1.0]), "Kp"),
        (lambda huge: p.PDTypeILC(H1=np.diag(huge), H2=[1500.0, 400.0]), "H1"),
    ],
)
def test_gains_beyond_the_bound_are_refused_naming_gain_and_bound(build, name):
    message = rf"gain {name} has an entry of magnitude 1e\+300, beyond the bound 1e\+12"
    with pytest.raises(ParameterError, match=message):
        build([1e300, 1e300])


def test_a_gain_at_the_bound_is_accepted():
    law = p.PDTypeILC(H1=[1e12, 1e12], H2=[1e12, 1.0])
    assert law.H1[0, 0] == 1e12


def test_a_config_with_h2_1e300_exits_2_naming_the_key_and_never_says_the_condition_holds(tmp_path, capsys):
    config = tmp_path / "huge.toml"
    config.write_text(
        '[robot]\nsource = "two_link"\n[gains]\nH1 = [1500.0, 800.0]\nH2 = [1e300, 1e300]\n'
        "[run]\ntrials = 1\nduration = 0.1\n",
        encoding="utf-8",
    )
    assert main(["run", str(config), "--out", str(tmp_path / "out")]) == 2
    out = capsys.readouterr()
    assert "gains.H2" in out.err and "1e+12" in out.err
    assert "convergence condition holds" not in out.out


def _csv(tmp_path: Path, degrees: float) -> Path:
    t = np.linspace(0.0, 1.0, 11)
    path = tmp_path / "traj.csv"
    rows = ["time,joint1,joint2"] + [f"{x},{degrees * math.sin(3 * x)},{-degrees * math.sin(3 * x)}" for x in t]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_a_csv_in_degrees_read_as_radians_warns_naming_the_joint_and_deg(tmp_path, two_link):
    """A 10° amplitude within two_link's ±4π limits: no error, but more than a turn as radians."""
    path = _csv(tmp_path, 10.0)
    with pytest.warns(PdtilcWarning, match=r"joint 'joint\d' reaches \|q\| = .* rad, more than a full turn") as rec:
        CsvReference.from_params({"file": str(path), "units": "rad"}, robot=two_link)
    assert sorted(re.findall(r"joint 'joint\d'", " ".join(str(w.message) for w in rec))) == [
        "joint 'joint1'",
        "joint 'joint2'",
    ]
    assert all('reference.units = "deg"' in str(w.message) for w in rec)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        CsvReference.from_params({"file": str(path), "units": "deg"}, robot=two_link)
        CsvReference.from_params({"file": str(_csv(tmp_path, 1.0)), "units": "rad"}, robot=two_link)


def test_waypoints_in_degrees_read_as_radians_warn(two_link):
    doc = {"times": [0.0, 1.0, 2.0], "positions": [[0.0, 0.0], [30.0, -5.0], [0.0, 0.0]]}
    with pytest.warns(PdtilcWarning, match=r"reference.positions: joint 'joint1' .*reference.units = \"deg\""):
        WaypointReference.from_params(doc, robot=two_link)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        WaypointReference.from_params({**doc, "units": "deg"}, robot=two_link)


# -- 10. clear errors, exit 2, instead of tracebacks ---------------------------------------------------------------


def test_a_non_utf8_urdf_is_a_parse_error(tmp_path, capsys):
    path = tmp_path / "latin1.urdf"
    path.write_bytes(TWO_LINK_XML.replace("<robot", "<!-- caf\xe9 --><robot", 1).encode("latin-1"))
    with pytest.raises(URDFParseError, match=r"is not UTF-8 text: byte 0xe9"):
        p.load_robot(path)
    config = tmp_path / "run.toml"
    config.write_text(f'[robot]\nsource = "{path}"\n', encoding="utf-8")
    assert main(["run", str(config), "--out", str(tmp_path / "out")]) == 2
    assert "not UTF-8" in capsys.readouterr().err


def test_a_non_utf8_csv_is_a_config_error(tmp_path, two_link):
    path = tmp_path / "traj.csv"
    path.write_bytes(b"time,joint1,joint2\n# \xb0 degrees\n0,0,0\n1,0.1,0.1\n")
    with pytest.raises(ConfigError, match=r"reference.file: .*traj.csv' is not UTF-8 text: byte 0xb0"):
        CsvReference.from_params({"file": str(path)}, robot=two_link)


def test_a_non_utf8_sweep_file_exits_2(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_bytes(b'# \xff\nbase = "paper"\n')
    with pytest.raises(ConfigError, match="is not UTF-8 text"):
        load_sweep(path)
    assert main(["sweep", str(path)]) == 2
    assert "not UTF-8" in capsys.readouterr().err


def _sweep_file(tmp_path: Path) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(
        '[base.robot]\nsource = "two_link"\n[base.run]\ntrials = 1\nduration = 0.1\n[axes]\n"surface.lam" = [0.5]\n',
        encoding="utf-8",
    )
    return path


@pytest.mark.parametrize(
    ("manifest", "message"),
    [
        (b"[1, 2, 3]", r"must hold a JSON object .*got list"),
        (b'{"fingerprint": ', r"cannot be read as the sweep's manifest"),
        (b"\xff\xfe{}", r"is not UTF-8 text"),
        (b"[" * 100_000 + b"]" * 100_000, r"nests deeper"),
        (b'{"axes": {}, "success": {"threshold": "low"}}', r"success.threshold must be a finite number"),
        (b'{"axes": [], "success": {}}', r"field 'axes' must be a JSON object"),
        (b'{"axes": {}, "success": {"bogus": 1}}', r"success has unknown key 'bogus'"),
    ],
)
def test_a_corrupt_or_non_object_sweep_json_exits_2(tmp_path, capsys, manifest, message):
    folder = tmp_path / "out"
    (folder / "points").mkdir(parents=True)
    (folder / "sweep.json").write_bytes(manifest)
    assert main(["sweep", str(folder), "--summary"]) == 2
    err = capsys.readouterr().err
    assert "sweep.json" in err and re.search(message, err), err


def test_a_non_object_sweep_json_in_the_out_folder_of_a_run_exits_2(tmp_path, capsys):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "sweep.json").write_text("[]", encoding="utf-8")
    assert main(["sweep", str(_sweep_file(tmp_path)), "--out", str(folder)]) == 2
    assert "must hold a JSON object" in capsys.readouterr().err


@pytest.mark.parametrize(
    "address", ["tcp://host:abc", "tcp://host", "foo://host:8786", "tcp:/host:8786", "tcp://host:99999", "a b:1"]
)
def test_a_malformed_scheduler_address_exits_2_before_anything_is_written(tmp_path, capsys, address):
    out = tmp_path / "out"
    assert main(["sweep", str(_sweep_file(tmp_path)), "--out", str(out), "--scheduler", address]) == 2
    assert "is not a Dask scheduler address" in capsys.readouterr().err
    assert not out.exists()


def test_valid_scheduler_addresses_pass():
    for address in ("tcp://10.0.0.5:8786", "10.0.0.5:8786", "tls://sched.example.org:8786", "tcp://[::1]:8786"):
        assert scheduler_address(address) == address
    with pytest.raises(ConfigError, match=r"dask.scheduler 'tcp://x:0'"):
        parse_sweep({"base": TINY_BASE, "dask": {"scheduler": "tcp://x:0"}})


@pytest.mark.parametrize(
    ("q", "v", "name"),
    [
        ("0.1, 0.2", [0.0, 0.0], "q_measured"),
        (["a", "b"], [0.0, 0.0], "q_measured"),
        ([0.0, 0.0], None, "v_measured"),
        ([True, False], [0.0, 0.0], "q_measured"),
        ([0.0, 0.0, 0.0], [0.0, 0.0], "q_measured"),
        ([[0.0], [0.0, 1.0]], [0.0, 0.0], "q_measured"),
    ],
)
def test_controller_step_with_a_string_or_bad_q_is_a_shape_error_naming_the_argument(two_link, q, v, name):
    ctrl = p.Controller(
        two_link,
        p.SinusoidReference.paper(),
        p.PredefinedTimeSurface.paper(Ts=0.05),
        p.PDTypeILC.paper(),
        period=1e-3,
        duration=0.01,
    )
    ctrl.start_trial()
    with pytest.raises(ShapeError, match=rf"{name} \[rad(/s)?\] must be 2 real numbers \(shape \(2,\), float\)"):
        ctrl.step(0.0, q, v)
    with pytest.raises(ParameterError, match=r"t \[s\] must be a number, got str"):
        ctrl.step("0", [0.0, 0.0], [0.0, 0.0])
    u = ctrl.step(0.0, np.array([[0.0], [1.0]]), (0.0, 0.0))  # any container of 2 numbers still works
    assert u.shape == (2,) and np.all(np.isfinite(u))
    assert isinstance(ShapeError("x"), PdtilcError)


def test_readme_states_the_gain_bound():
    from pdtilc_pin._validation import MAX_GAIN

    assert f"above {MAX_GAIN:.0e}".replace("+", "") in (ROOT / "README.md").read_text(encoding="utf-8")
