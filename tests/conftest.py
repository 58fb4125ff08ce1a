"""Fixtures shared by the test modules."""
from __future__ import annotations

import pytest

import rope_sim


@pytest.fixture(scope="module")
def pool():
    """One real simulator worker, shared by a module's tests (results equal serial execution)."""
    with rope_sim.Pool(1) as p:
        yield p


@pytest.fixture(scope="module")
def sim():
    """One rope simulator in this process, shared by a module's tests."""
    return rope_sim.RopeSim()
