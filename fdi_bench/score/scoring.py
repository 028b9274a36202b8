"""Scoring one run's alarms and scores against the truth (aggregation: ``metrics``).

Vocabulary as in river's drift evaluation, read as a monitoring engineer reads alarm
*episodes* (an alarm from its rise to its fall):

- a fault *event* is one interval during which a motor is faulty; it is *detected* at the
  first rise of that motor's alarm after its onset, with *detection delay* from onset to
  that rise. An alarm already on when the event begins (carried from an earlier event) is
  no detection: the event is *carried*, and detected only if that alarm falls and rises
  again before the event ends (otherwise it is missed);
- a *false-alarm onset* is a rise of either motor's alarm in settled healthy time. An
  alarm still on when a healthy stretch begins after an event is that event's clearing:
  within the suite's clearing allowance (from the fault's end) it is excused, past it
  its on-time is *false-alarm time*, but it is no new onset. An alarm already on when
  the run's first settled stretch begins (no event before) is one onset there.

Everything is evaluated after the settling time. Per-sample statistics skip
``transition`` seconds after every change of the fault state, where no detector can be
right yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from fdi_bench.numerics import _bits
from fdi_bench.score.metrics import TRADEOFF_FACTORS
from fdi_bench.sim.plant import get_plant
from fdi_bench.sim.signals import SignalSpec

__all__ = [
    "RunData",
    "default_spec",
    "event_metrics",
    "sample_metrics",
    "roc_auc",
    "roc_curve",
    "closed_loop_quality",
    "from_time",
    "tradeoff_curve",
    "SampleCounts",
    "SweepCounts",
]


def default_spec() -> SignalSpec:
    """The signal spec of the default plant: what the functions here score when no spec
    is given (records of a scenario always give their plant's)."""
    return get_plant().spec


def two_channels(spec: SignalSpec) -> SignalSpec:
    """``spec``, checked to have one or two fault channels: the counting kernels here
    (:func:`_sample_pass`, :func:`_scaled_onsets`) are written for two, their loop state
    in registers; a plant of one channel is counted as two whose second never alarms
    and is never faulty (:func:`_two_columns`), which gives its counts exactly.
    ValueError for more channels."""
    if not 1 <= len(spec.channels) <= 2:
        raise ValueError(
            f"the scoring kernels count one or two fault channels; plant {spec.plant!r} "
            f"has {len(spec.channels)} ({', '.join(spec.motors)})"
        )
    return spec


def _two_columns(a: np.ndarray, fill) -> np.ndarray:
    """``a`` (n, 1 or 2) as two columns, the missing one ``fill`` (a channel that never
    alarms: False, or a statistic of -inf); ``a`` itself when it has two."""
    if a.ndim == 2 and a.shape[1] == 1:
        return np.ascontiguousarray(np.hstack([a, np.full_like(a, fill)]))
    return a


@dataclass(frozen=True)
class RunData:
    """One entrant's scoring of one run, as registered metrics receive it.

    ``scores`` (n, k) and ``alarms`` (n, k, bool) per fault channel (motor), ``truth``
    the true fault state (n, k), ``mask`` the samples per-sample metrics use (after
    settling, off transitions), ``events`` the per-event records, ``thresholds`` per
    motor, ``healthy`` the samples of ``mask`` where no motor is faulty (None: not
    given), ``spec`` the plant's signal spec (channel and estimate names; None: the
    default plant's).
    """

    t: np.ndarray
    dt: float
    scores: np.ndarray
    estimates: dict
    alarms: np.ndarray
    truth: np.ndarray
    mask: np.ndarray
    events: list
    thresholds: tuple
    healthy: np.ndarray | None = None
    spec: SignalSpec | None = None

    @property
    def channels(self) -> SignalSpec:
        """The plant's signal spec (the default plant's when none was given)."""
        return self.spec if self.spec is not None else default_spec()


def event_metrics(
    t, alarm, truth, events, settling: float, t_end: float, diverged: bool = False,
    spec: SignalSpec | None = None,
) -> list[dict]:  # fmt: skip
    """One dict per fault event that starts after settling.

    Keys: motor, kind, start, end, detected (a rise of the motor's alarm during the
    event), delay (to that rise), carried (the motor's alarm was already on when the event
    began), isolated, isolation_delay, clearing_delay (events that end before the run
    does and whose alarm was on: from the end until the alarm falls), toggles (alarm rises
    on that motor during the event), lost_to_divergence (the run diverged before the event
    started: scored as missed, since a monitor that lost the plant detected nothing).
    ``spec``: the plant's signal spec, whose channel order the columns follow (None: the
    default plant's).
    """
    spec = spec or default_spec()
    out = []
    alarm = np.ascontiguousarray(alarm, dtype=np.bool_)
    truth = np.ascontiguousarray(truth, dtype=np.bool_)
    for ev in events:
        if ev.start < settling:
            continue
        if ev.start >= t_end:
            if diverged:
                out.append(
                    {
                        "motor": ev.motor,
                        "kind": ev.kind,
                        "start": float(ev.start),
                        "end": float(ev.end) if math.isfinite(ev.end) else None,
                        "detected": False,
                        "delay": None,
                        "carried": False,
                        "isolated": False,
                        "isolation_delay": None,
                        "clearing_delay": None,
                        "toggles": 0,
                        "lost_to_divergence": True,
                    }
                )
            continue
        m = spec.index(ev.motor)
        end = min(ev.end, t_end)
        i0, i1 = np.searchsorted(t, [ev.start, end], side="left")
        clears = math.isfinite(ev.end) and ev.end < t_end
        k, j, c, rises, carried = _event_pass(alarm, truth, m, int(i0), int(i1), clears)
        rec = {
            "motor": ev.motor,
            "kind": ev.kind,
            "start": float(ev.start),
            "end": float(ev.end) if math.isfinite(ev.end) else None,
            "detected": k >= 0,
            "delay": float(t[i0 + k] - ev.start) if k >= 0 else None,
            "carried": bool(carried),
            # Isolated: the alarm pattern equals the true fault pattern at some sample.
            "isolated": j >= 0,
            "isolation_delay": float(t[i0 + j] - ev.start) if j >= 0 else None,
            # Clearing: after the fault ends, when does this motor's alarm go quiet?
            "clearing_delay": float(t[i1 + c] - ev.end) if c >= 0 else None,
            "toggles": int(rises),
        }
        rec["lost_to_divergence"] = False
        out.append(rec)
    return out


def evaluation_mask(t, truth, settling: float, transition: float) -> np.ndarray:
    """Samples after settling and at least ``transition`` s after any fault-state change."""
    mask = t >= settling
    change = np.flatnonzero(np.any(truth[1:] != truth[:-1], axis=1)) + 1
    for c in change:
        i1 = np.searchsorted(t, t[c] + transition, side="left")
        mask[c:i1] = False
    return mask


def sample_metrics(
    t, alarm, truth, settling: float, transition: float, dt: float, mask=None, healthy=None,
    allowance: float = 0.0, spec: SignalSpec | None = None,
) -> dict:  # fmt: skip
    """Confusion matrix over the plant's classes (``spec.classes``: none, each channel,
    their combinations; ``spec`` None: the default plant's), and the false alarms of the
    monitor (either motor's alarm) in settled fault-free time, scored as episodes (see the
    module docstring): onsets, and false-alarm time with the clearing of an alarm carried
    out of a fault excused for ``allowance`` seconds after the fault ends.

    ``mask`` (:func:`evaluation_mask`) and ``healthy`` (``mask`` where no motor is faulty)
    are computed from the truth unless given (a caller scoring many alarm sets on one
    run computes them once).
    """
    if mask is None:
        mask = evaluation_mask(t, truth, settling, transition)
    if healthy is None:
        healthy = mask & ~np.any(truth, axis=1)
    counts = SampleCounts(allowance, dt, spec)
    counts.add(alarm, truth, mask, healthy)
    return counts.record()


class SampleCounts:
    """The counts :func:`sample_metrics` is made of, for a record fed piece by piece (a
    long healthy flight): :meth:`add` each piece's alarms, truth and masks in order, then
    :meth:`record` the fields. One piece gives :func:`sample_metrics` itself.
    ``spec``: the plant's signal spec, whose classes name the confusion cells (None: the
    default plant's)."""

    def __init__(self, allowance: float, dt: float, spec: SignalSpec | None = None):
        self.labels = two_channels(spec or default_spec()).classes
        self.n_codes = len(self.labels)  # the truth and alarm codes: 2 ** channels
        self.dt = float(dt)
        self.allow_n = int(round(allowance / dt))
        self.state = np.zeros(8, dtype=np.int64)  # see _sample_pass
        self.counts = np.zeros(20, dtype=np.int64)
        self.offset = 0

    def add(self, alarm, truth, mask, healthy) -> None:
        alarm = _two_columns(np.ascontiguousarray(alarm, dtype=np.bool_), False)
        truth = _two_columns(np.ascontiguousarray(truth, dtype=np.bool_), False)
        _sample_pass(
            alarm,
            truth,
            np.ascontiguousarray(mask, dtype=np.bool_),
            np.ascontiguousarray(healthy, dtype=np.bool_),
            self.allow_n, self.state, self.counts, self.offset,
        )  # fmt: skip
        self.offset += alarm.shape[0]

    def record(self) -> dict:
        counts = self.counts.copy()
        counts[self.state[6]] += self.state[7]  # the stretch the last piece ended in
        c = self.n_codes  # a one-channel plant's codes are the first two of four
        conf = counts[:16].reshape(4, 4)[:c, :c]
        n_fa, n_fa_time, n_excused, n_healthy = (int(v) for v in counts[16:])
        rec = {f"conf_{a}_{b}": int(conf[i, j]) for i, a in enumerate(self.labels)
               for j, b in enumerate(self.labels)}  # fmt: skip
        total = conf.sum()
        rec["sample_accuracy"] = float(np.trace(conf) / total) if total else None
        minutes = n_healthy * self.dt / 60.0
        rec["healthy_minutes"] = float(minutes)
        rec["false_alarms"] = n_fa
        rec["false_alarms_per_min"] = float(n_fa / minutes) if minutes > 0 else None
        rec["false_alarm_seconds"] = float(n_fa_time * self.dt)
        rec["clearing_seconds"] = float(n_excused * self.dt)
        rec["false_alarm_fraction"] = float(n_fa_time / n_healthy) if n_healthy else None
        return rec


@njit(cache=True)
def _sample_pass(alarm, truth, mask, healthy, allow_n, state, counts, offset):
    """One pass over a record's piece (``offset``: the index of its first sample): adds to
    ``counts`` the confusion matrix of the labels (0 none, 1 the first channel, 2 the
    second, 3 both) on ``mask`` (``counts[4 * truth + alarm]``, a stretch of one cell
    once it ends), and in ``healthy`` samples, for the monitor (either motor's alarm),
    the false-alarm onsets, the false-alarm samples, the excused clearing samples (an
    alarm carried out of a fault, less than ``allow_n`` samples after the fault's end)
    and the healthy samples (``counts[16:20]``). See the module docstring for the episode
    rules. ``state`` carries, from one piece to the next: the monitor's last alarm, a
    fault seen, in a fault, the clearing deadline (a record index), in a clearing, the
    last sample healthy, and the current cell and its length so far.

    The matrix gets a stretch of one (truth, alarm) cell at a time, when it ends: adding
    each sample to its cell in memory would make every sample wait for the last one's
    store (about 20 % of the pass)."""
    prev = state[0] != 0
    seen = state[1] != 0
    in_fault = state[2] != 0
    deadline = state[3]
    clearing = state[4] != 0
    was_healthy = state[5] != 0
    cell = state[6]
    run = state[7]
    n_fa = 0
    n_fa_time = 0
    n_excused = 0
    n_healthy = 0
    for k in range(alarm.shape[0]):
        f0 = truth[k, 0]
        f1 = truth[k, 1]
        a = alarm[k, 0] or alarm[k, 1]
        if mask[k]:
            c = 4 * (int(f0) + 2 * int(f1)) + int(alarm[k, 0]) + 2 * int(alarm[k, 1])
            if c != cell:
                counts[cell] += run
                cell, run = c, 0
            run += 1
        if f0 or f1:
            in_fault = True
            seen = True
        elif in_fault:
            in_fault = False
            deadline = offset + k + allow_n
        h = healthy[k]
        if h:
            n_healthy += 1
            if not was_healthy:  # a healthy stretch begins
                clearing = False
                if a:
                    if seen and prev:
                        clearing = True  # carried out of the fault: its clearing
                    else:
                        n_fa += 1  # on at the first settled sample, or a rise right here
            elif a and not prev:
                n_fa += 1
            if a:
                if clearing and offset + k < deadline:
                    n_excused += 1
                else:
                    n_fa_time += 1
            else:
                clearing = False
        was_healthy = h
        prev = a
    counts[16] += n_fa
    counts[17] += n_fa_time
    counts[18] += n_excused
    counts[19] += n_healthy
    state[0] = 1 if prev else 0
    state[1] = 1 if seen else 0
    state[2] = 1 if in_fault else 0
    state[3] = deadline
    state[4] = 1 if clearing else 0
    state[5] = 1 if was_healthy else 0
    state[6] = cell
    state[7] = run


@njit(cache=True)
def _event_pass(alarm, truth, m, i0, i1, clears):
    """One fault event of motor ``m`` over samples [i0, i1): offsets (from i0) of the
    first rise of the alarm and of the first sample with the alarm on and the whole
    pattern right, the alarm's rises, and (``clears``: the event ends inside the run,
    and the alarm was on during it) the offset from i1 of the first sample the alarm is
    off again; -1 where there is none. Last, whether the alarm was on at i0 - 1 (the
    event is carried: that alarm is no detection)."""
    k = -1
    j = -1
    rises = 0
    carried = i0 > 0 and alarm[i0 - 1, m]
    prev = carried
    for i in range(i0, i1):
        a = alarm[i, m]
        if a:
            if j < 0:
                right = True
                for q in range(alarm.shape[1]):
                    if alarm[i, q] != truth[i, q]:
                        right = False
                        break
                if right:
                    j = i - i0
            if not prev:
                rises += 1
                if k < 0:
                    k = i - i0
        prev = a
    c = -1
    if clears and (k >= 0 or carried):
        for i in range(i1, alarm.shape[0]):
            if not alarm[i, m]:
                c = i - i1
                break
    return k, j, c, rises, carried


def roc_auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """Area under the ROC curve of |score| for a boolean label (Mann-Whitney, ties halved)."""
    label = np.asarray(label, dtype=bool)
    n_pos, n_neg = int(label.sum()), int((~label).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    s = np.abs(score)
    # U = #(negative < positive) + #(ties) / 2, counted by bisection of the sorted classes:
    # an exact half-integer, so the same number as the rank sum minus n_pos (n_pos + 1) / 2.
    sp, sn = np.sort(s[label]), np.sort(s[~label])
    below = np.searchsorted(sn, sp, side="left")
    ties = np.searchsorted(sn, sp, side="right") - below
    u = float(below.sum()) + 0.5 * float(ties.sum())
    return float(u / (n_pos * n_neg))


def roc_curve(score: np.ndarray, label: np.ndarray, points: int = 200):
    """False-positive and true-positive rates of |score| > threshold, over thresholds."""
    s = np.abs(np.asarray(score, dtype=float))
    label = np.asarray(label, dtype=bool)
    thr = np.unique(np.quantile(s, np.linspace(0, 1, points)))[::-1]
    pos, neg = max(label.sum(), 1), max((~label).sum(), 1)
    # How many of each class lie above each threshold, by bisection of the sorted scores.
    sp, sn = np.sort(s[label]), np.sort(s[~label])
    tpr = (sp.size - np.searchsorted(sp, thr, side="right")) / pos
    fpr = (sn.size - np.searchsorted(sn, thr, side="right")) / neg
    return np.concatenate([[0.0], fpr, [1.0]]), np.concatenate([[0.0], tpr, [1.0]])


@njit(cache=True, error_model="numpy")
def masked(values, mask, count):
    """``values[mask]`` (``count`` of them, in order) as a new contiguous array: the values
    numpy's boolean indexing gives (so the same sums), in one pass that reads a column of
    an (n, 2) array in place."""
    out = np.empty(count)
    j = 0
    for i in range(values.shape[0]):
        if mask[i]:
            out[j] = values[i]
            j += 1
    return out


@njit(cache=True, error_model="numpy")
def masked_square_error(values, mask, reference):
    """``(values[mask] - reference) ** 2`` (``reference`` already masked) in one pass:
    the same values as numpy's (so the same mean), without its two temporaries."""
    out = np.empty(reference.shape[0])
    j = 0
    for i in range(values.shape[0]):
        if mask[i]:
            d = values[i] - reference[j]
            out[j] = d * d
            j += 1
    return out


def from_time(t: np.ndarray, t0: float) -> slice:
    """The samples at or after ``t0`` of ascending times ``t``, as a slice: a view that
    holds the same values in the same order as the mask ``t >= t0`` would copy out (so
    the same sums)."""
    return slice(int(np.searchsorted(t, t0, side="left")), None)


def closed_loop_quality(trace, after: float, v_eq: float | None) -> dict:
    """Fault-tolerant-control side: angle deviations, control effort and chattering.

    ``after`` is the first fault onset (or the settling time if there is none); ``v_eq``
    the input each channel holds at the operating point (the plant's
    :meth:`~fdi_bench.sim.plant.Plant.trim_input`; None: no deviation from it is given).
    Chattering is the RMS of the input minus its 0.5 s moving average. The outputs are
    named by the trace's spec (``rms_<output>_deg``, ``peak_<output>_deg``).
    """
    w = from_time(trace.time, after)
    rec = {"cl_after": float(after)}
    if w.start >= len(trace.time):
        return rec
    outputs = trace.spec.outputs
    # Each output in the unit figures show it in: radians as degrees (by what np.degrees
    # multiplies by), any other unit as it is.
    scale = np.array([180.0 / math.pi if (o.unit, o.shown) == ("rad", "deg") else 1.0
                      for o in outputs])  # fmt: skip
    V = np.ascontiguousarray(trace.inputs[w])
    k = max(1, int(round(0.5 / trace.dt)))
    # The arrays whose means are taken, made here: numpy backs large arrays with huge
    # pages, which the kernel's own allocations would not get (a quarter slower).
    n, m, c = len(trace.time) - w.start, V.shape[0], V.shape[1]
    sq, effort, dev = np.empty((len(outputs), n)), np.empty((m, c)), np.empty((m, c))
    chatter = np.empty((max(m - k + 1, 0), c))
    peaks = np.empty(len(outputs))
    v_eq = None if v_eq is None else float(v_eq)
    saturated = _quality_passes(
        trace.states, w.start, scale, V, 0.0 if v_eq is None else v_eq, k,
        trace.scenario.actuator.V_max - 1e-9,
        sq, peaks, effort, dev, chatter,
    )  # fmt: skip
    # The means are numpy's, over the values numpy's expressions give (the outputs in
    # their shown unit squared, V^2, ...): the same pairwise sums, so the same bits.
    for i, o in enumerate(outputs):
        unit = o.shown or o.unit
        rec[f"rms_{o.name}_{unit}"] = float(np.sqrt(np.mean(sq[i])))
        rec[f"peak_{o.name}_{unit}"] = float(peaks[i])
    rec["effort_rms_V"] = float(np.sqrt(np.mean(effort)))
    if v_eq is not None:
        rec["effort_dev_rms_V"] = float(np.sqrt(np.mean(dev)))
    if m > k:
        rec["chattering_V"] = float(np.sqrt(np.mean(chatter)))
    rec["saturated_fraction"] = float(saturated / V.size)
    return rec


@njit(cache=True, inline="always")
def _peak(peak, p):
    """The running ``np.max``: a NaN, once met, stays."""
    return p if (p > peak or p != p) and peak == peak else peak


@njit(cache=True, error_model="numpy")
def _quality_passes(states, start, scale, V, v_eq, k, v_sat, sq, peaks, effort, dev,
                    chatter):  # fmt: skip
    """What :func:`closed_loop_quality` takes the means of, in a few passes instead of a
    dozen numpy temporaries: into row j of ``sq`` the squared output j (the state's
    column j, times ``scale[j]``) from sample ``start`` on, into ``peaks`` their peak
    magnitudes; into ``effort`` and ``dev`` V^2 and (V - v_eq)^2; into ``chatter`` the
    squared deviation of V from its moving average over ``k`` samples, whose sums are
    ``np.cumsum``'s (the same additions in the same order). Returns the count of
    |V| >= ``v_sat``. Each value comes from the operations numpy's expressions do."""
    for j in range(sq.shape[0]):  # an output at a time: its peak stays in a register
        f = scale[j]
        p = -np.inf
        for i in range(sq.shape[1]):
            a = states[start + i, j] * f
            sq[j, i] = a * a
            p = _peak(p, abs(a))
        peaks[j] = p
    saturated = 0
    for i in range(V.shape[0]):
        for c in range(V.shape[1]):
            v = V[i, c]
            effort[i, c] = v * v
            d = v - v_eq
            dev[i, c] = d * d
            if abs(v) >= v_sat:
                saturated += 1
    for c in range(V.shape[1]):
        lo = 0.0  # cumsum of [0; V] at the window's start, and at its end
        hi = 0.0
        for i in range(min(k, V.shape[0])):
            hi += V[i, c]
        for i in range(chatter.shape[0]):
            d = V[k - 1 + i, c] - (hi - lo) / k
            chatter[i, c] = d * d
            if i + k < V.shape[0]:
                hi += V[i + k, c]
            lo += V[i, c]
    return saturated


# ---------------------------------------------------------------------------------------
# Threshold-free trade-off: delay against false alarms as the level is swept


@njit(cache=True)
def latched(g, clear, latch):
    """The level an alarm on ``g`` must be below not to be on: ``g`` itself, or (``latch``:
    an alarm that rises at g > level falls only when g <= ``clear``) the running maximum of
    ``g`` since it was last at or below ``clear``. An alarm at level c is on iff this > c."""
    out = np.empty_like(g)
    m = -np.inf
    for k in range(g.shape[0]):
        x = g[k]
        if not latch or x <= clear or x > m:
            m = x
        out[k] = m
    return out


@njit(cache=True)
def onsets_at_levels(e, healthy, levels, first_fault=-1):
    """For each of the ascending ``levels`` c, the onsets of ``e > c`` in healthy samples,
    by the episode rules of :func:`sample_metrics` (the reference the fused pass of
    :func:`tradeoff_curve` is tested against).

    Level c rises at sample k iff e[k-1] <= c < e[k], so one pass adds one to the levels in
    [e[k-1], e[k]) by a difference array. At the start of a healthy stretch, e[k-1] is the
    value before it when a fault came earlier (``first_fault``, the first faulty sample,
    is below k: an alarm carried out of a fault is its clearing, no onset), and -inf
    otherwise (an alarm on when settled time begins is an onset); ``first_fault`` < 0:
    no fault in the run.
    """
    n_lv = levels.shape[0]
    diff = np.zeros(n_lv + 1, dtype=np.int64)
    prev = -np.inf
    was = False
    for k in range(e.shape[0]):
        x = e[k]
        if not healthy[k]:
            was = False
            continue
        if not was:
            prev = e[k - 1] if 0 <= first_fault < k else -np.inf
        if x > prev:
            diff[np.searchsorted(levels, prev)] += 1
            diff[np.searchsorted(levels, x)] -= 1
        prev = x
        was = True
    return np.cumsum(diff[:n_lv])


@njit(cache=True)
def first_rise(e, t, i0, i1, start, levels):
    """For each ascending level c, the time from ``start`` to the first rise of ``e > c``
    in [i0, i1): the first sample k there with e[k-1] <= c < e[k] (e[i0 - 1] the value
    before the window, -inf at the record's start), NaN if there is none. A level already
    exceeded at i0 - 1 (an alarm carried into the window) rises only after e falls to it.

    Each rise step [e[k-1], e[k]) gives its time to the levels in it that have none yet;
    those are found by a "next level without a time" pointer with path halving, so that
    every level is handed out once."""
    n_lv = levels.shape[0]
    out = np.full(n_lv, np.nan)
    nxt = np.arange(n_lv + 1)  # nxt[j] == j: level j has no time yet (n_lv: none left)
    left = n_lv
    prev = e[i0 - 1] if i0 > 0 else -np.inf
    for k in range(i0, i1):
        x = e[k]
        if x > prev:
            j = np.searchsorted(levels, prev)
            hi = np.searchsorted(levels, x)
            while True:
                while nxt[j] != j:  # the next level from j without a time
                    nxt[j] = nxt[nxt[j]]
                    j = nxt[j]
                if j >= hi:
                    break
                out[j] = t[k] - start
                nxt[j] = j + 1
                left -= 1
            if left == 0:
                break
        prev = x
    return out


def tradeoff_curve(
    t, stat, thresholds, clear, healthy, events, dt: float, first_fault: int = -1,
    spec: SignalSpec | None = None,
) -> dict | None:  # fmt: skip
    """One run's false alarms and detection delays at every level of the sweep.

    The level of motor m is c = f x ``thresholds[m]`` for each factor f of
    :data:`~fdi_bench.score.metrics.TRADEOFF_FACTORS` (1 is the calibrated level); the
    alarm at a level is on while the decision statistic ``stat`` (n, 2) exceeds it, or,
    with ``clear`` given, from then until the statistic falls to ``clear`` (CUSUM: 0).
    Confirmation and hold windows of a rule are not swept. False alarms are the onsets of
    either motor's alarm in ``healthy`` samples, by the episode rules of
    :func:`sample_metrics` (``first_fault``: the run's first faulty sample, -1 for none);
    each event (a dict of :func:`event_metrics`) gets the delay to its motor's first rise
    at each level (a level whose alarm is on when the event begins is carried: it counts
    only if it falls and rises again before the event ends).

    Returns None when a threshold is not a finite positive number (nothing to scale).
    Otherwise a dict of lists, one value per factor: ``false_alarms`` (either motor) and,
    per motor, ``false_alarms_<m>``, ``detected_<m>`` and ``delay_sum_<m>`` (seconds,
    over detected events), with ``events_<m>`` and ``healthy_hours``; ``<m>`` the channel
    names of ``spec`` (None: the default plant's).
    """
    motors = two_channels(spec or default_spec()).motors
    thr = np.asarray(thresholds, dtype=np.float64)
    if thr.shape != (len(motors),) or not np.all(np.isfinite(thr) & (thr > 0)):
        return None
    if thr.shape == (1,):  # one channel, counted as two whose second never alarms
        thr = np.array([thr[0], 1.0])
        stat = _two_columns(np.asarray(stat, dtype=np.float64), -np.inf)
    latch = clear is not None
    c = float(clear) if latch else 0.0
    lv = TRADEOFF_FACTORS
    healthy = np.ascontiguousarray(healthy, dtype=np.bool_)
    tab, k0 = _level_table(lv)
    diff = np.zeros((3, lv.size + 1), dtype=np.int64)
    e = _scaled_onsets(
        np.asarray(stat, dtype=np.float64), thr, c, latch, healthy, lv, tab, k0,
        int(first_fault), 0, sweep_state(), diff, True,
    )  # fmt: skip
    onsets = np.cumsum(diff[:, : lv.size], axis=1)
    out: dict = {
        "healthy_hours": float(healthy.sum() * dt / 3600.0),
        "false_alarms": onsets[2].tolist(),
    }
    t_end = float(t[-1] + dt) if len(t) else 0.0
    for m, motor in enumerate(motors):
        em = e[m]
        out[f"false_alarms_{motor}"] = onsets[m].tolist()
        det = np.zeros(lv.size, dtype=np.int64)
        dsum = np.zeros(lv.size)
        n_ev = 0
        for ev in events:
            if ev["motor"] != motor:
                continue
            n_ev += 1
            if ev.get("lost_to_divergence"):
                continue
            end = t_end if ev["end"] is None else min(float(ev["end"]), t_end)
            i0, i1 = np.searchsorted(t, [ev["start"], end], side="left")
            d = first_rise(em, t, int(i0), int(i1), float(ev["start"]), lv)
            hit = ~np.isnan(d)
            det += hit
            dsum[hit] += d[hit]
        out[f"events_{motor}"] = n_ev
        out[f"detected_{motor}"] = det.tolist()
        out[f"delay_sum_{motor}"] = dsum.tolist()
    return out


# A float's bits above this one (sign, exponent, 7 bits of mantissa) name its bucket: 128
# per octave, each spanning a ratio of 2^(1/128), less than the levels' 10^(1/20).
_BUCKET_SHIFT = 45
_TABLES: dict[bytes, tuple[np.ndarray, int]] = {}


def _level_table(levels: np.ndarray) -> tuple[np.ndarray, int]:
    """For :func:`_bin`: per bucket of positive floats from that of ``levels[0]`` to just
    past that of ``levels[-1]``, ``searchsorted(levels, its lowest float)``, and the first
    bucket's number (levels not all positive: an empty range, every bin walked from 0)."""
    key = levels.tobytes()
    if key not in _TABLES:
        if levels.size == 0 or not levels[0] > 0:
            _TABLES[key] = (np.zeros(1, dtype=np.int64), np.iinfo(np.int64).max >> 1)
        else:
            k0, k1 = (int(b) >> _BUCKET_SHIFT for b in levels[[0, -1]].view(np.int64))
            lows = (np.arange(k0, k1 + 2, dtype=np.int64) << _BUCKET_SHIFT).view(np.float64)
            _TABLES[key] = (np.searchsorted(levels, lows).astype(np.int64), k0)
    return _TABLES[key]


@njit(cache=True, inline="always")
def _bin(levels, n_lv, tab, k0, x):
    """``np.searchsorted(levels, x)`` (the first level >= x), walked from the bin of the
    lowest float in x's bucket: a bucket holds at most one level, so at most a step. The
    walk goes both ways, so the answer is the bisection's for any x and any start."""
    k = (_bits(x) >> _BUCKET_SHIFT) - k0  # negative for x below the first bucket (or < 0)
    i = 0 if k < 0 else tab[min(k, tab.shape[0] - 1)]
    while i < n_lv and levels[i] < x:
        i += 1
    while i > 0 and levels[i - 1] >= x:
        i -= 1
    return i


@njit(cache=True, error_model="numpy")
def _scaled_onsets(stat, thr, clear, latch, healthy, levels, tab, k0, first_fault, offset,
                   state, diff, keep):  # fmt: skip
    """:func:`latched` per motor over its threshold, e (2, n; returned with ``keep``,
    else (2, 0)), and in one pass the :func:`onsets_at_levels` of each motor's e and of
    their maximum (rows 0, 1, 2), added to ``diff`` (their difference arrays); ``tab``,
    ``k0``: :func:`_level_table` of ``levels``; ``first_fault`` as there, a record index;
    ``offset``: the record index of this piece's first sample. ``state`` carries from one
    piece of a record to the next: the running maxima of latched, the last healthy
    sample's e and their bins, the previous sample's e, whether it was healthy.

    The loop state is kept in scalars, not small arrays, so that it stays in registers
    (1.3 to 2 times faster on a 10^6-sample record; the same operations in the same
    order). A sample's bin is looked up by its bits rather than bisected, and kept for the
    next sample (the same bins); the maximum's bin is the larger motor's. A rise within one
    bin adds and takes one at the same place, so it is skipped: noise crossing no level
    then touches no counter, and a sample does not wait for the last one's store to the
    same counter (a fifth faster on a decision rule's |score|; the same counts). A healthy
    stretch after a fault starts from the sample before it (its bins looked up there)."""
    n = stat.shape[0]
    n_lv = levels.shape[0]
    e = np.empty((2, n if keep else 0))
    run0, run1 = state[0], state[1]  # the running maxima of latched
    p0, p1, p2 = state[2], state[3], state[4]  # the last healthy sample's e (and max)
    b0, b1, b2 = int(state[5]), int(state[6]), int(state[7])  # their bins (0 for -inf)
    q0, q1 = state[8], state[9]  # the previous sample's e, healthy or not
    was = state[10] != 0.0  # the previous sample was healthy
    thr0, thr1 = thr[0], thr[1]
    for k in range(n):
        g = stat[k, 0]
        if not latch or g <= clear or g > run0:
            run0 = g
        g = stat[k, 1]
        if not latch or g <= clear or g > run1:
            run1 = g
        x0 = run0 / thr0
        x1 = run1 / thr1
        if keep:
            e[0, k] = x0
            e[1, k] = x1
        if not healthy[k]:
            was = False
            q0, q1 = x0, x1
            continue
        if not was:  # a healthy stretch begins
            if 0 <= first_fault < offset + k:  # after a fault: from the sample before it
                p0, p1 = q0, q1
                p2 = max(q0, q1)
                b0 = _bin(levels, n_lv, tab, k0, p0)
                b1 = _bin(levels, n_lv, tab, k0, p1)
                b2 = b0 if p0 >= p1 else b1
            else:
                p0 = p1 = p2 = -np.inf
                b0 = b1 = b2 = 0
            was = True
        x2 = max(x0, x1)
        c0 = _bin(levels, n_lv, tab, k0, x0)
        c1 = _bin(levels, n_lv, tab, k0, x1)
        c2 = c0 if x0 >= x1 else c1  # searchsorted is monotone
        if x0 > p0 and c0 != b0:
            diff[0, b0] += 1
            diff[0, c0] -= 1
        if x1 > p1 and c1 != b1:
            diff[1, b1] += 1
            diff[1, c1] -= 1
        if x2 > p2 and c2 != b2:
            diff[2, b2] += 1
            diff[2, c2] -= 1
        p0, p1, p2 = x0, x1, x2
        b0, b1, b2 = c0, c1, c2
        q0, q1 = x0, x1
    state[0], state[1], state[2], state[3], state[4] = run0, run1, p0, p1, p2
    state[5], state[6], state[7], state[8], state[9] = b0, b1, b2, q0, q1
    state[10] = 1.0 if was else 0.0
    return e


def sweep_state() -> np.ndarray:
    """The state :func:`_scaled_onsets` starts a record from."""
    s = np.zeros(11)
    s[:5] = -np.inf
    s[8:10] = -np.inf
    return s


class SweepCounts:
    """The trade-off sweep's false-alarm onsets at every level for a record fed piece by
    piece (a long healthy flight, no event): :meth:`add` each piece's statistic and
    healthy samples in order, then :meth:`curve` (the fields of :func:`tradeoff_curve`;
    ``spec`` as there)."""

    def __init__(self, thresholds, clear, dt: float, spec: SignalSpec | None = None):
        self.motors = two_channels(spec or default_spec()).motors
        thr = np.asarray(thresholds, dtype=np.float64)
        self.ok = thr.shape == (len(self.motors),) and bool(np.all(np.isfinite(thr) & (thr > 0)))
        self.thr = np.array([thr[0], 1.0]) if self.ok and thr.shape == (1,) else thr
        self.latch, self.clear = clear is not None, float(clear) if clear is not None else 0.0
        self.dt = float(dt)
        self.state = sweep_state()
        self.diff = np.zeros((3, TRADEOFF_FACTORS.size + 1), dtype=np.int64)
        self.offset = 0
        self.healthy = 0

    def add(self, stat, healthy) -> None:
        healthy = np.ascontiguousarray(healthy, dtype=np.bool_)
        if self.ok:
            tab, k0 = _level_table(TRADEOFF_FACTORS)
            _scaled_onsets(
                _two_columns(np.asarray(stat, dtype=np.float64), -np.inf), self.thr,
                self.clear, self.latch, healthy, TRADEOFF_FACTORS, tab, k0, -1, self.offset,
                self.state, self.diff, False,
            )  # fmt: skip
        self.offset += healthy.shape[0]
        self.healthy += int(np.count_nonzero(healthy))

    def curve(self) -> dict | None:
        if not self.ok:
            return None
        onsets = np.cumsum(self.diff[:, : TRADEOFF_FACTORS.size], axis=1)
        zeros = [0] * TRADEOFF_FACTORS.size
        out: dict = {"healthy_hours": self.healthy * self.dt / 3600.0,
                     "false_alarms": onsets[2].tolist()}  # fmt: skip
        for m, motor in enumerate(self.motors):
            out[f"false_alarms_{motor}"] = onsets[m].tolist()
            out[f"events_{motor}"] = 0
            out[f"detected_{motor}"] = list(zeros)
            out[f"delay_sum_{motor}"] = [0.0] * TRADEOFF_FACTORS.size
        return out
