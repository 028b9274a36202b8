"""Measurement noise of one run, and the measured value a kernel computes from it."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.sim.randomness import generator

__all__ = ["MeasurementNoise", "measured"]

# Noise streams are keyed so that switching gyros on does not change the outputs' noise.
_STREAM_OUTPUTS, _STREAM_GYROS = 1, 2


class MeasurementNoise:
    """The measurement noise of one run, drawn sample by sample in order: drawing it in
    pieces gives the same numbers as drawing it at once. Public: from the seed alone;
    held out: keyed by the salt over the seed and the drawn scenario's content. One
    column per measured output (and per rate, with gyros)."""

    def __init__(self, sc, seed: int, salt: int | None = None):
        self.sc = sc
        spec = sc.spec
        self.n_out, self.n_rates = len(spec.outputs), len(spec.rates)
        content = None if salt is None else sc.content()
        self.outputs = generator([seed, _STREAM_OUTPUTS], salt, content)
        self.gyros = generator([seed, _STREAM_GYROS], salt, content) if sc.sensors.gyros else None

    def draw(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Output and gyro noise for the next ``n`` samples (gyros: empty without gyros)."""
        sc, m = self.sc, self.n_out
        a = sc.sensors.noise
        noise = self.outputs.uniform(-a, a, size=(n, m)) if a > 0 else np.zeros((n, m))
        if self.gyros is not None:
            b = sc.sensors.gyro_noise
            r = self.n_rates
            gyro = self.gyros.uniform(-b, b, size=(n, r)) if b > 0 else np.zeros((n, r))
        else:
            gyro = np.zeros((0, self.n_rates))
        if sc.feedback == "truth":
            noise[:] = 0.0
        return noise, gyro


@njit(cache=True, inline="always")
def measured(x, noise, quantum):
    """An output as measured: ``x`` plus noise, rounded to the encoder quantum if any."""
    y = x + noise
    if quantum > 0.0:
        y = math.floor(y / quantum + 0.5) * quantum
    return y
