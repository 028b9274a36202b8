"""Shared fixtures: closed-loop traces are simulated once per test session."""

from __future__ import annotations

import pytest

import fdi_bench


@pytest.fixture(autouse=True)
def _own_record_store(tmp_path_factory, monkeypatch):
    """Each test gets an empty shared record store (``fdi-bench run``'s default), so no
    test reuses another's records; numba's kernel cache (set when fdi_bench was imported)
    stays shared."""
    monkeypatch.setenv("FDI_BENCH_CACHE_DIR", str(tmp_path_factory.mktemp("user-cache")))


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
