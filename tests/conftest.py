"""Shared fixtures: loaded robots are cached per session (loading UR5/Panda costs ~50 ms)."""

from __future__ import annotations

import pytest

import pdtilc_pin as p


@pytest.fixture(scope="session")
def two_link() -> p.Robot:
    return p.load_robot("two_link")


@pytest.fixture(scope="session")
def ur5() -> p.Robot:
    return p.load_robot("ur5")


@pytest.fixture(scope="session")
def panda() -> p.Robot:
    return p.load_robot("panda")  # fingers locked by default
