"""`fdi-bench detect --plot`: the figure draws what its legend lists (issue 37, item 1)."""

import numpy as np
import pytest


@pytest.fixture
def drawn(monkeypatch):
    """The figures saved while a test runs, kept open."""
    from fdi_bench.report import figures

    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, path, close=True: figs.append(fig))
    return figs


def test_detect_plot_has_no_threshold_entry_without_a_threshold_line(tmp_path, drawn):
    import fdi_bench
    from fdi_bench.cli import main

    sc = fdi_bench.load_scenario("back-persistent").with_changes(
        {"duration": 32.0, "sample_period": 2e-3}
    )
    log = tmp_path / "rig.csv"
    fdi_bench.simulate(sc).measured_frame().to_csv(log, index=False)
    assert main(["detect", "diff-residual", str(log), "--plot", str(tmp_path / "r.png")]) == 0
    (fig,) = drawn
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 2  # front and back residuals
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    lines = [ln for ax in axes for ln in ax.get_lines()]
    assert len(lines) == 2  # the two residuals, no threshold line (none is known)
    assert labels == []  # a log says nothing of faults, and no threshold is drawn
    assert np.isfinite(lines[0].get_ydata()).all()
