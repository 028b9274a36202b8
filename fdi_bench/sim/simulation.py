"""Closed-loop simulation: :func:`simulate` turns a scenario and a seed into a :class:`Trace`.

The scenario names its plant (``[plant] kind``); the plant runs the loop
(:meth:`fdi_bench.sim.plant.Plant.start`, a numba kernel in the plant's folder).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from fdi_bench.sim.scenario import Scenario, load_scenario
from fdi_bench.sim.trace import Trace
from fdi_bench.validation import check_number

__all__ = ["Trace", "simulate", "simulate_chunks"]


def _scenario_and_seed(scenario, seed, salt) -> tuple[Scenario, int]:
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    return sc.drawn(seed, salt), seed


def simulate(scenario: Scenario | str, seed: int = 0, salt: int | None = None) -> Trace:
    """Simulate the closed loop of ``scenario`` with measurement noise drawn from ``seed``.

    The same scenario and seed give a bit-identical trace. A run that leaves the workspace
    of its plant or goes non-finite stops there and is flagged (``trace.diverged``). Ranges
    in the scenario are drawn from ``seed`` (and ``salt``, for held-out draws); the trace's
    ``scenario`` is the drawn one.
    """
    sc, seed = _scenario_and_seed(scenario, seed, salt)
    return next(sc.system.start(sc, seed, salt).pieces(sc.n_steps))


def simulate_chunks(
    scenario: Scenario | str, seed: int = 0, chunk: float = 60.0, salt: int | None = None
) -> Iterator[Trace]:
    """The run of :func:`simulate` in consecutive pieces of about ``chunk`` seconds.

    Only one piece is in memory at a time, so a run of hours stays bounded; joined, the
    pieces equal the one-piece trace bit for bit (the loop's state and the noise streams
    carry over). Each piece's ``time`` continues the last; a run that diverges ends with
    the piece in which it did.
    """
    sc, seed = _scenario_and_seed(scenario, seed, salt)
    check_number(chunk, low=0.0, low_open=True)
    per = max(1, int(round(chunk / sc.sample_period))) * sc.ratio
    return sc.system.start(sc, seed, salt).pieces(per)
