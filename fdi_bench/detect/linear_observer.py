"""Linear fault-estimating observers of a plant's linear channels, for the model-based
baselines.

The design model is the plant's :meth:`~fdi_bench.sim.plant.Plant.linear_channels`: each
channel a linear model with one input, formed from the plant's inputs (a row of a mixing
matrix, less an offset: the operating point), seeing some of the measured outputs. Each
channel is augmented

- optionally with an actuator lag, one state w per channel: mu w' = -w + (u + f), so
  that B drives w instead of the dynamics (``mu = 0``: not modelled);
- with one actuator-fault state f that adds to the input, u + f (the fault reaches the
  plant exactly as the commanded input does), last in the state vector.

The fault states are unknown inputs; the channel's score and estimate weights
(:class:`~fdi_bench.sim.plant.LinearChannel`) map them to one score ``r_<channel>`` and
one estimate ``dV_<channel>`` per actuator channel of the plant.

A detector (``kalman``, ``pi-observer``) only chooses the gain; sampled at the record's
period the observer is the linear recursion x <- Phi x + B u + L y, run by
:func:`observer_run` on every channel.
"""

from __future__ import annotations

import math

import control
import numpy as np
from numba import njit

from fdi_bench.detect.detector import Detector, Measurements, StreamInfo
from fdi_bench.numerics import kernel_input
from fdi_bench.sim.plant import LinearChannel, get_plant
from fdi_bench.sim.signals import SignalSpec

__all__ = [
    "ChannelObserver",
    "channel_models",
    "pack_observer",
    "observer_state",
    "observer_run",
    "sensor_variance",
]


def _augment(sys: control.StateSpace, mu: float, name: str) -> control.StateSpace:
    A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    states = list(sys.state_labels)
    if mu > 0.0:  # the input reaches the dynamics through w
        n = A.shape[0]
        A = np.block([[A, B], [np.zeros((1, n)), -np.ones((1, 1)) / mu]])
        B = np.vstack([np.zeros((n, 1)), np.ones((1, 1)) / mu])
        C = np.hstack([C, np.zeros((C.shape[0], 1))])
        states.append("w")
    n = A.shape[0]
    A = np.block([[A, B], [np.zeros((1, n + 1))]])  # f' = 0 (driven by noise in a filter)
    B = np.vstack([B, np.zeros((1, 1))])
    C = np.hstack([C, np.zeros((C.shape[0], 1))])
    states.append("f")
    return control.ss(A, B, C, np.zeros((C.shape[0], 1)), states=states, name=name)


def channel_models(
    channels: tuple[LinearChannel, ...], mu: float = 0.0
) -> tuple[control.StateSpace, ...]:
    """The plant's linear channels with the fault state (last) and, optionally, the lag.

    Parameters
    ----------
    channels : tuple of LinearChannel
        The plant's linear design model (``plant.linear_channels(model)``).
    mu : float
        Actuator lag to model, seconds; 0 leaves it out.

    Returns
    -------
    tuple of StateSpace
        Per channel: its states[, w], f; its outputs; one input.
    """
    for ch in channels:
        if ch.system.ninputs != 1:
            raise ValueError(f"linear channel {ch.name}: needs one input, has {ch.system.ninputs}")
    return tuple(_augment(ch.system, mu, ch.name) for ch in channels)


def pack_observer(Phi: np.ndarray, B: np.ndarray, L: np.ndarray) -> np.ndarray:
    """One channel's sampled observer x <- Phi x + B u + L y packed for the kernel, as
    the transpose of [Phi | B | L] (shape n + 1 + p by n)."""
    return np.ascontiguousarray(np.hstack([Phi, B, L]).T, dtype=np.float64)


def _initial_states(C: np.ndarray) -> list[int]:
    """Per output, the state it measures alone (a unit row of C), or -1."""
    out = []
    for row in np.asarray(C, dtype=float):
        nz = np.flatnonzero(row)
        out.append(int(nz[0]) if nz.size == 1 and row[nz[0]] == 1.0 else -1)
    return out


def observer_state(channels: tuple[LinearChannel, ...], packed: tuple[np.ndarray, ...]):
    """Fresh kernel arguments for the packed observers of ``channels``: (state, design).

    ``state`` = (x_hat per channel, zero-padded (channels, n_max); [started]; work);
    ``design`` = (the packed observers, zero-padded (channels, rows_max, n_max); mixing
    (channels, inputs); offsets; score weights (actuators, channels); estimate weights;
    sizes (channels, 2): n, p; the outputs each channel sees and the states they start,
    (channels, p_max) each, -1 for none).
    """
    nc = len(channels)
    if nc == 0 or len(packed) != nc:
        raise ValueError(f"{nc} linear channels, {len(packed)} packed observers")
    n_max = max(P.shape[1] for P in packed)
    rows_max = max(P.shape[0] for P in packed)
    p_max = max(len(ch.outputs) for ch in channels)
    P_all = np.zeros((nc, rows_max, n_max))
    sizes = np.zeros((nc, 2), dtype=np.int64)
    seen = np.full((nc, p_max), -1, dtype=np.int64)
    start = np.full((nc, p_max), -1, dtype=np.int64)
    for c, (ch, P) in enumerate(zip(channels, packed, strict=True)):
        n, p = P.shape[1], len(ch.outputs)
        if P.shape[0] != n + 1 + p:
            raise ValueError(f"channel {ch.name}: packed observer of shape {P.shape}")
        P_all[c, : P.shape[0], :n] = P
        sizes[c] = (n, p)
        seen[c, :p] = ch.outputs
        start[c, :p] = _initial_states(ch.system.C)
    mixing = np.array([ch.mixing for ch in channels], dtype=np.float64)
    offsets = np.array([ch.offset for ch in channels], dtype=np.float64)
    scores = np.array([ch.scores for ch in channels], dtype=np.float64).T.copy()
    estimates = np.array([ch.estimates for ch in channels], dtype=np.float64).T.copy()
    st = (np.zeros((nc, n_max)), np.zeros(1), np.zeros(n_max))
    design = (P_all, mixing, offsets, scores, estimates, sizes, seen, start)
    return st, design


class ChannelObserver(Detector):
    """Base of the detectors that are a sampled linear observer of a plant's linear
    channels (any plant with :meth:`~fdi_bench.sim.plant.Plant.linear_channels`).

    A subclass validates its parameters and returns one packed observer per channel from
    ``_observers(channels, model, info)``; stepping and the batch kernel are shared. The
    estimates are the plant's ``dV_<channel>``.
    """

    def _estimate_names(self, spec: SignalSpec) -> tuple[str, ...]:
        return spec.estimate_names

    def _observers(
        self, channels: tuple[LinearChannel, ...], model, info: StreamInfo
    ) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    def _channels(self, model, info: StreamInfo) -> tuple[LinearChannel, ...]:
        try:
            return tuple(get_plant(info.plant).linear_channels(model))
        except NotImplementedError as exc:
            raise ValueError(f"{self.display_name}: {exc}") from None

    def _reset(self, info: StreamInfo) -> None:
        model = self._design_model(info)

        def design():
            channels = self._channels(model, info)
            return observer_state(channels, tuple(self._observers(channels, model, info)))

        # The gains (python-control designs, 3 to 120 ms) are kept per model; the state
        # is made afresh from the kept one.
        st, self._design = self._kept_design(model, info, design)
        self._st = tuple(np.zeros_like(a) for a in st)
        self._n_outputs = len(info.spec.outputs)
        self._n_inputs = len(info.spec.channels)

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        return observer_run(
            kernel_input(y[None, : self._n_outputs]),
            kernel_input(u[None, : self._n_inputs]),
            self._st,
            self._design,
        )[0]

    def _run(self, meas: Measurements) -> np.ndarray:
        return observer_run(
            kernel_input(meas.angles),
            kernel_input(meas.inputs),
            self._st,
            self._design,
        )


# ---------------------------------------------------------------------------------------
# Kernel: ``update`` runs it on one sample, so that the two agree bit for bit. The loop is
# written out (no helper that takes arrays): numba compiles such calls to slower code.


@njit(cache=True, error_model="numpy")
def observer_run(outputs, inputs, st, design):
    """Every channel's observer per sample; returns (n, 2 m) = [scores, estimates] for
    the plant's m actuator channels.

    ``st`` = (x_hat per channel, [started], work), updated in place; ``design`` as
    :func:`observer_state` makes it. The states that outputs measure alone start at the
    first measurement, every other state at 0 (the operating point). Each packed observer
    is the transpose of [Phi | B | L]: column-wise accumulation keeps the n sums
    independent (and vectorizable). A channel's input is ``mixing . inputs - offset``,
    summed in input order; its fault estimate (its last state) adds into the scores and
    estimates by their weights, in channel order.

    The channels are independent until then, so each runs over the whole record in turn
    (its loop's sizes fixed, as a loop over the channels per sample would not be: that
    compiles to code ~3x slower).
    """
    x, started, work = st
    P, mixing, offsets, scores, estimates, sizes, seen, start = design
    nc = P.shape[0]
    n_in = mixing.shape[1]
    m = scores.shape[0]
    n = outputs.shape[0]
    f = np.empty((n, nc))  # each channel's fault estimate per sample
    for c in range(nc):
        xc, Pc = x[c], P[c]
        nx, p = sizes[c, 0], sizes[c, 1]
        mix, offset = mixing[c], offsets[c]
        if started[0] == 0.0 and n > 0:
            for q in range(p):
                if start[c, q] >= 0:
                    xc[start[c, q]] = outputs[0, seen[c, q]]
        y0 = seen[c, 0]
        for k in range(n):
            u = mix[0] * inputs[k, 0]
            for j in range(1, n_in):
                u += mix[j] * inputs[k, j]
            u = u - offset
            y = outputs[k, y0]
            for i in range(nx):
                work[i] = Pc[nx, i] * u + Pc[nx + 1, i] * y
            for q in range(1, p):
                y = outputs[k, seen[c, q]]
                for i in range(nx):
                    work[i] += Pc[nx + 1 + q, i] * y
            for j in range(nx):
                xj = xc[j]
                for i in range(nx):
                    work[i] += Pc[j, i] * xj
            for i in range(nx):
                xc[i] = work[i]
            f[k, c] = work[nx - 1]
    if n > 0:
        started[0] = 1.0
    out = np.empty((n, 2 * m))
    for k in range(n):
        for a in range(m):
            r = scores[a, 0] * f[k, 0]
            e = estimates[a, 0] * f[k, 0]
            for c in range(1, nc):
                r += scores[a, c] * f[k, c]
                e += estimates[a, c] * f[k, c]
            out[k, a] = r
            out[k, m + a] = e
    return out


def sensor_variance(noise: float, pulses, n: int) -> np.ndarray:
    """Variance of each of ``n`` output measurements: uniform noise of half-width
    ``noise`` (a^2 / 3) plus, with encoders of ``pulses`` per revolution (one per output),
    quantization q^2 / 12, q = 2 pi / N."""
    var = np.full(n, noise**2 / 3.0)
    if pulses is not None:
        q = 2.0 * math.pi / np.asarray(pulses, dtype=float)
        var = var + q**2 / 12.0
    return var
