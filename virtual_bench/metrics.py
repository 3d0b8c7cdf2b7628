"""Accuracy metrics of a bench run: the estimate against the simulator's truth, per tick.

Definitions (also in ``docs/bench.md``):

- The *evaluated* ticks are those after ``warmup_s`` (the observer converging from rest is not an
  error of the estimate) at which the estimator sent a frame.
- ``tl_rms_error_nm`` and ``tl_max_abs_error_nm``: RMS and maximum of |T_L,est - T_L,true| over
  the evaluated ticks.
- A *step* is a change of the true T_L by more than ``step_threshold_nm`` within
  ``step_window_s`` (a grade or surface step, a dyno load step); its size is the difference of
  the true T_L just after and just before it.
- *Settled* ticks are evaluated ticks at least ``settle_guard_s`` after the last step or gear
  shift, with no shift in progress; runs of them at least ``min_window_s`` long are the *settled
  windows*. ``tl_steady_error_pct`` = 100 * sum_w n_w |mean_w(error)| / sum_w n_w |mean_w(T_L)|:
  the bias left when the estimate has settled, relative to the load, weighted by window length.
  ``tl_steady_bias_nm`` is the signed mean error over all settled ticks.
- ``settling_time_s``: for each step, the time after it until |error| stays within 5 % of the
  step size (until the next step or the end); the worst over all steps, None without steps.
  A step whose error never settles before the next event counts as the whole interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class MetricSettings:
    """Thresholds of the metric definitions above."""

    warmup_s: float = 2.0
    step_threshold_nm: float = 40.0
    step_window_s: float = 0.1
    settle_guard_s: float = 1.5
    min_window_s: float = 1.0
    settling_band: float = 0.05


@dataclass(frozen=True, slots=True)
class LoadStep:
    """A step of the true load found in a run."""

    time_s: float
    size_nm: float
    settling_time_s: float


@dataclass(frozen=True, slots=True)
class AccuracyMetrics:
    """The estimate's accuracy over one run."""

    tl_rms_error_nm: float
    tl_max_abs_error_nm: float
    tl_steady_error_pct: float | None
    tl_steady_bias_nm: float | None
    settling_time_s: float | None
    steps: tuple[LoadStep, ...]
    settled_windows: int
    evaluated_ticks: int


def find_steps(
    t: FloatArray, tl_true: FloatArray, settings: MetricSettings
) -> list[tuple[int, int]]:
    """Index ranges (onset, last) of the true-load steps in a run.

    The onset is the tick of the steepest change inside the flagged range, so a settling time
    is measured from when the load actually stepped.
    """
    if t.size < 2:
        return []
    dt = float(np.median(np.diff(t)))
    lag = max(1, round(settings.step_window_s / dt))
    change = np.zeros_like(tl_true)
    change[lag:] = np.abs(tl_true[lag:] - tl_true[:-lag])
    flagged = np.flatnonzero(change > settings.step_threshold_nm)
    steps: list[tuple[int, int]] = []
    for index in flagged:
        if steps and index - steps[-1][1] <= lag:
            steps[-1] = (steps[-1][0], int(index))
        else:
            steps.append((int(index) - lag, int(index)))
    jumps = np.abs(np.diff(tl_true, prepend=tl_true[0]))
    return [(first + int(np.argmax(jumps[first : last + 1])), last) for first, last in steps]


def accuracy_metrics(
    t: FloatArray,
    tl_true: FloatArray,
    tl_est: FloatArray,
    shift_active: BoolArray,
    settings: MetricSettings | None = None,
) -> AccuracyMetrics:
    """Compute the accuracy metrics from per-tick columns (see the module docstring)."""
    settings = settings or MetricSettings()
    t = np.asarray(t, dtype=np.float64)
    tl_true = np.asarray(tl_true, dtype=np.float64)
    tl_est = np.asarray(tl_est, dtype=np.float64)
    shift_active = np.asarray(shift_active, dtype=bool)
    error = tl_est - tl_true
    evaluated = (t >= t[0] + settings.warmup_s) & np.isfinite(tl_est) if t.size else t > 0
    if not evaluated.any():
        nan = float("nan")
        return AccuracyMetrics(nan, nan, None, None, None, (), 0, 0)
    rms = float(np.sqrt(np.mean(error[evaluated] ** 2)))
    max_abs = float(np.max(np.abs(error[evaluated])))

    step_ranges = find_steps(t, tl_true, settings)
    events = np.zeros(t.size, dtype=bool)
    for first, last in step_ranges:
        events[first : last + 1] = True
    events |= shift_active
    settled = evaluated & ~shift_active & (_time_since_last(t, events) >= settings.settle_guard_s)
    steady_pct, steady_bias, windows = _steady_error(t, tl_true, error, settled, settings)

    steps = _settling(t, tl_true, error, evaluated, step_ranges, shift_active, settings)
    worst = max((s.settling_time_s for s in steps), default=None)
    return AccuracyMetrics(
        tl_rms_error_nm=rms,
        tl_max_abs_error_nm=max_abs,
        tl_steady_error_pct=steady_pct,
        tl_steady_bias_nm=steady_bias,
        settling_time_s=worst,
        steps=tuple(steps),
        settled_windows=windows,
        evaluated_ticks=int(evaluated.sum()),
    )


def _time_since_last(t: FloatArray, events: BoolArray) -> FloatArray:
    """Seconds since the most recent tick flagged in ``events`` (inf before the first)."""
    last_index = np.where(events, np.arange(t.size), -1)
    np.maximum.accumulate(last_index, out=last_index)
    since = np.full(t.size, np.inf)
    seen = last_index >= 0
    since[seen] = t[seen] - t[last_index[seen]]
    return since


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """Half-open index ranges of the True runs in ``mask``."""
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _steady_error(
    t: FloatArray,
    tl_true: FloatArray,
    error: FloatArray,
    settled: BoolArray,
    settings: MetricSettings,
) -> tuple[float | None, float | None, int]:
    weighted_bias = weighted_load = 0.0
    biases: list[FloatArray] = []
    windows = 0
    for start, stop in _runs(settled):
        if t[stop - 1] - t[start] < settings.min_window_s:
            continue
        windows += 1
        n = stop - start
        weighted_bias += n * abs(float(np.mean(error[start:stop])))
        weighted_load += n * abs(float(np.mean(tl_true[start:stop])))
        biases.append(error[start:stop])
    if not windows or weighted_load == 0.0:
        return None, None, windows
    return 100.0 * weighted_bias / weighted_load, float(np.mean(np.concatenate(biases))), windows


def _settling(
    t: FloatArray,
    tl_true: FloatArray,
    error: FloatArray,
    evaluated: BoolArray,
    step_ranges: list[tuple[int, int]],
    shift_active: BoolArray,
    settings: MetricSettings,
) -> list[LoadStep]:
    steps: list[LoadStep] = []
    for number, (first, last) in enumerate(step_ranges):
        if not evaluated[first]:
            continue
        end = step_ranges[number + 1][0] if number + 1 < len(step_ranges) else t.size
        shifts = np.flatnonzero(shift_active[last + 1 : end])
        if shifts.size:  # a gear shift after the step starts a transient of its own
            end = last + 1 + int(shifts[0])
        size = float(tl_true[min(last + 1, t.size - 1)] - tl_true[max(first - 1, 0)])
        band = settings.settling_band * abs(size)
        outside = np.flatnonzero(np.abs(error[first:end]) > band)
        if outside.size == 0:
            settle = 0.0
        else:
            settle_index = min(first + int(outside[-1]) + 1, t.size - 1)
            settle = float(t[settle_index] - t[first])
        steps.append(LoadStep(time_s=float(t[first]), size_nm=size, settling_time_s=settle))
    return steps
