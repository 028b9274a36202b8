"""Fixtures of the report's tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def captured(monkeypatch):
    """The figures a plot function draws, kept open instead of saved."""
    from fdi_bench.report import figures

    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, path, close=True: figs.append(fig))
    yield figs
    import matplotlib.pyplot as plt

    for f in figs:
        plt.close(f)
