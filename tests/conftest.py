"""Shared fixtures: closed-loop traces are simulated once per test session."""

from __future__ import annotations

import pytest

import fdi_bench


@pytest.fixture(scope="session")
def paper_trace():
    return fdi_bench.simulate("paper", seed=0)


@pytest.fixture(scope="session")
def fault_free_trace():
    return fdi_bench.simulate("fault-free", seed=0)


@pytest.fixture(scope="session")
def kf_traces():
    return {k: fdi_bench.simulate(f"kf-model-{k}", seed=0) for k in ("0.4", "0.3", "0.2")}


@pytest.fixture(scope="session")
def persistent_traces():
    """The single persistent faults of Section 5 (gamma = 0.7 at 30 s), front and back."""
    return {m: fdi_bench.simulate(f"{m}-persistent", seed=0) for m in ("front", "back")}
