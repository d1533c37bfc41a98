"""Format 2 of a saved run: lossless arrays, a user reference's samples in the npz, format 1 still read."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pdtilc_pin as p
from pdtilc_pin.exceptions import ResultFormatError
from pdtilc_pin.results import ILCResult, decode_array, encode_array
from saved_runs import replace_member


class Wave:
    """A user's reference class (not registered): saved as samples."""

    def position(self, t):
        return np.array([0.3 * np.sin(2 * t), 0.2 * np.cos(t)])

    def velocity(self, t):
        return np.array([0.6 * np.cos(2 * t), -0.2 * np.sin(t)])

    def acceleration(self, t):
        return np.array([-1.2 * np.sin(2 * t), -0.2 * np.cos(t)])


@pytest.fixture(scope="module")
def run() -> ILCResult:
    return p.run_ilc(
        p.load_robot("two_link"),
        Wave(),
        p.PredefinedTimeSurface.paper(Ts=0.5),
        p.PDTypeILC.paper(),
        trials=2,
        duration=1.0,
        seed=1,
    )


def _same_bits(a, b):
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def test_codec_round_trips_any_bits():
    rng = np.random.default_rng(0)
    cases = [
        rng.standard_normal((500, 3)),
        np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 1.7976931348623157e308] * 3),
        rng.integers(0, 2**63, 64).view(np.float64),  # arbitrary bit patterns (NaN payloads too)
        np.zeros((1, 2)),
        np.linspace(0.0, 20.0, 20001),
    ]
    for a in cases:
        assert _same_bits(decode_array(encode_array(a), a.shape), a)


def test_a_blob_that_does_not_match_its_shape_is_refused():
    blob = encode_array(np.arange(10.0))
    with pytest.raises(ValueError, match="does not inflate to the 88 bytes"):
        decode_array(blob, (11,))
    with pytest.raises(ValueError, match="does not inflate"):
        decode_array(blob, (9,))  # never inflated past the bytes the shape allows


def test_user_reference_samples_go_into_the_npz(run, tmp_path):
    run.save(tmp_path / "run")
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert doc["format"] == 2 and doc["arrays"] == "delta5-zz-shuffle-zlib"
    ref = doc["meta"]["reference"]
    samples, n = len(run.meta["reference"]["times"]), len(run.meta["joint_names"])
    assert ref["type"] == "sampled"
    assert ref["positions"] == {"@npz": [samples, n]} and ref["times"] == {"@npz": [samples]}
    assert (tmp_path / "run" / "metrics.json").stat().st_size < 20_000
    back = ILCResult.load(tmp_path / "run")
    assert back.meta["reference"] == run.meta["reference"]  # the lists are back, value for value
    for a, b in zip(run.trials, back.trials):
        for name in a.ARRAYS:
            assert _same_bits(getattr(a, name), getattr(b, name)), name


def test_format_1_folders_still_load(run, tmp_path):
    folder = tmp_path / "old"
    folder.mkdir()
    np.savez(folder / "trials.npz", **run._arrays(range(1, len(run) + 1)))
    doc = run._metrics_doc("single")
    doc["format"] = 1
    (folder / "metrics.json").write_text(json.dumps(doc))
    back = ILCResult.load(folder)
    assert all(_same_bits(a.u, b.u) for a, b in zip(run.trials, back.trials))


def test_unknown_formats_and_codecs_are_refused_by_name(run, tmp_path):
    run.save(tmp_path / "run")
    path = tmp_path / "run" / "metrics.json"
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "format": 3}))
    with pytest.raises(ResultFormatError, match="has format 3; this version reads formats 1, 2"):
        ILCResult.load(tmp_path / "run")
    path.write_text(json.dumps({**doc, "arrays": "lz4"}))
    with pytest.raises(ResultFormatError, match="arrays 'lz4' is unknown"):
        ILCResult.load(tmp_path / "run")


def _header(shape, descr="|u1"):
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def test_encoded_members_are_checked_by_their_header_first(run, tmp_path):
    folder = run.save(tmp_path / "run")
    replace_member(folder, "trial1_q", _header((10**11,)) + b"\0" * 64)  # claims 100 GB
    with pytest.raises(ResultFormatError, match=r"'trial1_q' holds 100000000000 encoded bytes; at most \d+"):
        ILCResult.load(folder)
    folder = run.save(tmp_path / "run2")
    replace_member(folder, "trial1_v", _header((1001, 2), "<f8") + b"\0" * 16016)  # a raw member in format 2
    with pytest.raises(ResultFormatError, match=r"'trial1_v' must be encoded bytes \(uint8"):
        ILCResult.load(folder)
    folder = run.save(tmp_path / "run3")
    blob = encode_array(run.trials[0].u)
    replace_member(folder, "trial1_u", _header((len(blob) - 9,)) + blob[:-9].tobytes())  # truncated stream
    with pytest.raises(ResultFormatError, match=r"'trial1_u' is not an encoded array of shape \(1001, 2\)"):
        ILCResult.load(folder)


def test_a_sampled_reference_with_its_own_sample_count_round_trips(tmp_path):
    """A registered SampledReference (CSV, waypoints) keeps its own samples, not the run's grid: saved and loaded."""
    robot = p.load_robot("two_link")
    times = np.linspace(0.0, 1.0, 7)
    ref = p.SampledReference(times=times, positions=np.column_stack([np.sin(times), np.cos(times)]))
    result = p.run_ilc(robot, ref, p.PredefinedTimeSurface(Ts=0.4), p.PDTypeILC.paper(), trials=1, duration=1.0, seed=0)
    result.save(tmp_path / "run")
    back = ILCResult.load(tmp_path / "run")
    assert back.meta["reference"] == result.meta["reference"]
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert doc["meta"]["reference"]["times"] == {"@npz": [len(result.meta["reference"]["times"])]}


def test_a_reference_marker_claiming_too_much_is_refused(run, tmp_path):
    run.save(tmp_path / "run")
    path = tmp_path / "run" / "metrics.json"
    doc = json.loads(path.read_text())
    doc["meta"]["reference"]["times"] = {"@npz": [10**9]}
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultFormatError, match="meta.reference.times"):
        ILCResult.load(tmp_path / "run")


def test_a_reference_member_is_checked_by_its_header_first(run, tmp_path):
    """The reference's encoded samples go through the trials' header check: more bytes than deflate could make
    of the declared shape are refused before the member is read."""
    run.save(tmp_path / "run")
    replace_member(tmp_path / "run", "reference_times", array=np.zeros(1_000_000, dtype=np.uint8))
    with pytest.raises(ResultFormatError, match=r"'reference_times' holds 1000000 encoded bytes"):
        ILCResult.load(tmp_path / "run")
