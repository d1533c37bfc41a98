"""Runs overlapped on a thread pool give the serial loop's results bit for bit (app/parallel.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pdtilc_pin.app.compare import compare_laws
from pdtilc_pin.app.config import load_config, shipped_configs
from pdtilc_pin.app.parallel import parallel_map, worker_count
from pdtilc_pin.app.robustness import SCENARIOS, run_robustness
from pdtilc_pin.exceptions import ParameterError


def test_order_is_kept_and_errors_surface():
    assert parallel_map(lambda x: x * x, range(7), workers=3) == [x * x for x in range(7)]

    def boom(x):
        if x == 2:
            raise ValueError("two")
        return x

    with pytest.raises(ValueError, match="two"):
        parallel_map(boom, range(4), workers=2)


def test_workers_from_the_environment(monkeypatch):
    monkeypatch.setenv("PDTILC_WORKERS", "1")
    assert worker_count() == 1
    monkeypatch.setenv("PDTILC_WORKERS", "0")
    with pytest.raises(ParameterError, match="PDTILC_WORKERS must be an integer >= 1.*'0'"):
        worker_count()
    monkeypatch.setenv("PDTILC_WORKERS", "two")
    with pytest.raises(ParameterError, match="'two'"):
        worker_count()


def _config():
    return load_config(shipped_configs()["paper"]).with_overrides(trials=2, duration=2.0, seed=3, Ts=0.8)


def _arrays(outcome):
    return [(t.q, t.v, t.u, t.e) for t in outcome.result.trials]


@pytest.mark.slow
def test_compare_in_parallel_is_the_serial_run(monkeypatch):
    laws = ["paper", "realisable", "pd"]
    monkeypatch.setenv("PDTILC_WORKERS", "1")
    serial = compare_laws(_config(), laws, progress=False)
    monkeypatch.setenv("PDTILC_WORKERS", "3")
    threaded = compare_laws(_config(), laws, progress=False)
    assert [o.label or o.law for o in serial.outcomes] == [o.label or o.law for o in threaded.outcomes]
    assert serial.setup == threaded.setup and serial.notes == threaded.notes
    for a, b in zip(serial.outcomes, threaded.outcomes):
        da, db = a.to_dict(), b.to_dict()
        da.pop("wall_s"), db.pop("wall_s")
        assert da == db
        for xs, ys in zip(_arrays(a), _arrays(b)):
            for x, y in zip(xs, ys):
                np.testing.assert_array_equal(x, y)  # bit for bit, not to a tolerance


@pytest.mark.slow
def test_robustness_in_parallel_is_the_serial_run(monkeypatch):
    kw = dict(laws=("paper", "realisable"), scenarios=SCENARIOS[:3], ablations=False)
    monkeypatch.setenv("PDTILC_WORKERS", "1")
    serial = run_robustness(_config(), **kw)
    monkeypatch.setenv("PDTILC_WORKERS", "2")
    threaded = run_robustness(_config(), **kw)
    assert [repr(r) for r in serial] == [repr(r) for r in threaded]
