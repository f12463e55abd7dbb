"""
Performance metrics of one closed-loop run, and a Markdown table comparing controllers.

All inputs are sampled time series: ``t`` (s, strictly increasing), the task error
``e = y_des - y`` (m), the applied joint torque ``tau`` (N m) and, optionally, the commanded
torque ``tau_cmd`` (N m). Integrals and time means use the trapezoid rule over the samples, so
uneven sampling (e.g. logged ROS stamps) is weighted correctly; a time with the torque at its
limit counts each sample as held until the next one (a zero-order hold, like a control
command).

Besides the error, a run is judged by the quality of its command: a controller whose command
swings between its limits is broken on hardware even with a tiny steady-state error. The
torque-quality metrics (``torque_*``, ``time_at_limit_after_transient_s``) are computed on the
commanded torque over a window that starts ``torque_window_s`` after the first sample.

Metric keys carry their units in the name; every value is a plain ``float`` or ``None``, so the
dict is json-serialisable as it is.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = ['METRIC_KEYS', 'MetricsError', 'TORQUE_AT_LIMIT_RTOL', 'compute_metrics',
           'summary_table']

# Relative tolerance for "at the limit": a clipped command equals the limit up to rounding.
_SATURATION_RTOL = 1e-9

# Relative tolerance of the torque-quality "at the limit" metrics: a command within 2 % of the
# limit counts as held at it. A low-pass filtered (or rate-limited) command that is pushed into
# the limit approaches it only asymptotically, so the tight _SATURATION_RTOL would miss it.
TORQUE_AT_LIMIT_RTOL = 0.02

METRIC_KEYS = (
    'steady_state_error_m',
    'rms_error_m',
    'max_abs_error_m',
    'max_abs_error_after_transient_m',
    'final_abs_error_m',
    'overshoot_percent',
    'overshoot_m',
    'settling_time_s',
    'settling_time_abs_s',
    'settle_band_m',
    'settle_band_abs_m',
    'control_energy_n2m2s',
    'peak_torque_nm',
    'time_in_saturation_s',
    'saturation_fraction',
    'duration_s',
    'torque_window_start_s',
    'torque_std_nm',
    'torque_chatter_nm_per_s',
    'torque_at_limit_fraction',
    'time_at_limit_after_transient_s',
)


class MetricsError(ValueError):
    """The signals or options given to :func:`compute_metrics` cannot be evaluated."""


def _series(name: str, x: Any, n: int | None, ndims: tuple[int, ...]) -> np.ndarray:
    """Return ``x`` as a finite float array with ``ndim`` in ``ndims`` and ``n`` rows."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MetricsError(f'{name} must be a numeric array: {exc}') from None
    if arr.ndim not in ndims:
        shapes = ' or '.join({1: '(N,)', 2: '(N, a)'}[d] for d in ndims)
        raise MetricsError(f'{name} must have shape {shapes}, got shape {arr.shape}')
    if n is not None and arr.shape[0] != n:
        raise MetricsError(
            f'{name} has {arr.shape[0]} samples but t has {n}; pass signals of equal length')
    bad = ~np.isfinite(arr)
    if bad.any():
        first = int(np.flatnonzero(bad.reshape(arr.shape[0], -1).any(axis=1))[0])
        raise MetricsError(
            f'{name} contains NaN or inf (first at sample {first}); drop or fill those '
            'samples before computing metrics')
    return arr


def _positive(name: str, value: Any, unit: str) -> float:
    """Return ``value`` as a finite float > 0, or raise :class:`MetricsError`."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise MetricsError(f'{name} must be a number > 0 ({unit}), got {value!r}') from None
    if not math.isfinite(out) or out <= 0.0:
        raise MetricsError(f'{name} must be a finite number > 0 ({unit}), got {value!r}')
    return out


def _integral(t: np.ndarray, x: np.ndarray) -> float:
    """Trapezoid integral of ``x`` (N,) over ``t`` (N,)."""
    return float(np.sum(0.5 * (x[1:] + x[:-1]) * np.diff(t)))


def _time_mean(t: np.ndarray, x: np.ndarray) -> float:
    """Time-weighted mean of ``x`` over its samples; the plain value for a single sample."""
    span = float(t[-1] - t[0])
    if span <= 0.0:
        return float(np.mean(x))
    return _integral(t, x) / span


def _settling_time(t: np.ndarray, deviation: np.ndarray, band: float) -> float | None:
    """
    Time from ``t[0]`` until ``deviation`` (N,) enters ``[0, band]`` for good.

    The crossing between the last sample outside the band and the next one is interpolated
    linearly, so the result does not depend on the sample grid to first order. Returns 0 if
    the signal is never outside and ``None`` if it is outside at the last sample.
    """
    excess = deviation - band
    outside = excess > 0.0
    if outside[-1]:
        return None
    if not outside.any():
        return 0.0
    k = int(np.flatnonzero(outside)[-1])
    frac = excess[k] / (excess[k] - excess[k + 1])
    return float(t[k] + frac * (t[k + 1] - t[k]) - t[0])


def check_metric_options(duration: float, transient_s: float = 1.0,
                         final_window_s: float = 2.0, settle_band_percent: float = 2.0,
                         settle_band_abs_m: float = 0.001, torque_window_s: float = 10.0
                         ) -> tuple[float, float, float, float, float]:
    """
    Return the metric options of :func:`compute_metrics` as floats.

    They are checked against a run of ``duration`` seconds (its series' span, t[-1] - t[0]); a
    scenario checks them with this before it runs.

    :raises MetricsError: an option that is not a number in its range, or a window that does
        not fit in the run.
    """
    try:
        transient_s = float(transient_s)
        final_window_s = float(final_window_s)
    except (TypeError, ValueError):
        raise MetricsError('transient_s and final_window_s must be numbers (s)') from None
    if not math.isfinite(transient_s) or transient_s < 0.0:
        raise MetricsError(f'transient_s must be a finite number >= 0 (s), got {transient_s!r}')
    if transient_s >= duration:
        raise MetricsError(
            f'transient_s={transient_s:g} s is not shorter than the run ({duration:g} s); '
            'lower transient_s or run longer')
    final_window_s = _positive('final_window_s', final_window_s, 's')
    if final_window_s > duration:
        raise MetricsError(
            f'final_window_s={final_window_s:g} s is longer than the run ({duration:g} s); '
            'lower final_window_s or run longer')
    settle_band_percent = _positive('settle_band_percent', settle_band_percent, '%')
    settle_band_abs_m = _positive('settle_band_abs_m', settle_band_abs_m, 'm')
    try:
        torque_window_s = float(torque_window_s)
    except (TypeError, ValueError):
        raise MetricsError(
            f'torque_window_s must be a number >= 0 (s after t[0]), got {torque_window_s!r}') \
            from None
    if not math.isfinite(torque_window_s) or torque_window_s < 0.0:
        raise MetricsError(
            f'torque_window_s must be a finite number >= 0 (s after t[0]), got '
            f'{torque_window_s!r}; pass e.g. 0 for the whole run')
    return transient_s, final_window_s, settle_band_percent, settle_band_abs_m, torque_window_s


def compute_metrics(t: Any, e: Any, tau: Any, *, y: Any = None, y_des: Any = None,
                    transient_s: float = 1.0, final_window_s: float = 2.0,
                    step_initial: float | None = None, step_final: float | None = None,
                    settle_band_percent: float = 2.0, settle_band_abs_m: float = 0.001,
                    torque_limit: Any = None, tau_cmd: Any = None,
                    torque_window_s: float = 10.0) -> dict[str, float | None]:
    """
    Compute the performance metrics of one run.

    :param t: sample times, shape (N,), s, strictly increasing, N >= 2.
    :param e: task error ``y_des - y``, shape (N,), m.
    :param tau: applied joint torque, shape (N,) or (N, a) for ``a`` active joints, N m.
    :param y: measured task coordinate, shape (N,), m; needed for the overshoot and the step
        settling time (if omitted but ``y_des`` is given, ``y = y_des - e``).
    :param y_des: reference, shape (N,), m; only used to recover ``y``.
    :param transient_s: s after ``t[0]`` at which the transient is over; the RMS error and
        ``max_abs_error_after_transient_m`` use ``t >= t[0] + transient_s``.
    :param final_window_s: length of the final window for the steady-state error, s.
    :param step_initial: start of a point-to-point move, m (e.g. the trajectory's
        ``initial_value()``); required with ``step_final``.
    :param step_final: end of the move, m (e.g. the trajectory's ``final_value()``);
        ``None`` (what a tracking trajectory's ``final_value()`` gives) means no step, and
        ``step_initial`` is then ignored.
    :param settle_band_percent: step settling band, % of ``|step_final - step_initial|``.
    :param settle_band_abs_m: absolute settling band on ``|e|``, m (works for tracking too).
    :param torque_limit: actuator limit, N m, scalar or shape (a,); ``None`` skips the
        saturation and at-limit metrics.
    :param tau_cmd: commanded joint torque (what the controller sent, before the actuator's
        deadband and saturation), shape (N,) or (N, a) with the joints of ``tau``, N m;
        ``None`` uses ``tau``. The torque-quality metrics are computed on it.
    :param torque_window_s: start of the torque-quality window, s after ``t[0]``; the window
        is ``t >= t[0] + torque_window_s``. If it is not shorter than the run (or leaves
        fewer than 2 samples), the window is the last ``final_window_s`` instead;
        ``torque_window_start_s`` records the start used.
    :returns: dict with the keys of :data:`METRIC_KEYS`, in that order, each a float or
        ``None``:

        * ``steady_state_error_m``: time mean of ``|e|`` over the last ``final_window_s``.
        * ``rms_error_m``: RMS of ``e`` after the transient.
        * ``max_abs_error_m`` / ``max_abs_error_after_transient_m``: max ``|e|`` over the whole
          run / after the transient.
        * ``final_abs_error_m``: ``|e|`` at the last sample.
        * ``overshoot_m`` / ``overshoot_percent``: largest excursion of ``y`` beyond
          ``step_final`` in the direction of the move (0 if it never passes it), in m and in %
          of the step; ``None`` without a step.
        * ``settling_time_s``: from ``t[0]`` to the last exit of ``|y - step_final|`` from the
          band ``settle_band_m``; ``settling_time_abs_s``: the same for ``|e|`` and
          ``settle_band_abs_m``. ``None`` if outside the band at the end.
        * ``settle_band_m`` / ``settle_band_abs_m``: the bands used, m.
        * ``control_energy_n2m2s``: integral of ``sum_joints tau^2 dt``, N^2 m^2 s.
        * ``peak_torque_nm``: max ``|tau|`` over samples and joints.
        * ``time_in_saturation_s`` / ``saturation_fraction``: time (and fraction of the run)
          with any joint at ``|tau| >= (1 - 1e-9) * torque_limit``; ``None`` without a limit.
        * ``duration_s``: ``t[-1] - t[0]``.

        Torque quality, on the commanded torque ``tau_cmd`` over the window
        ``t >= t[0] + torque_window_start_s`` (for several joints the largest over joints):

        * ``torque_window_start_s``: the window start used, s after ``t[0]``.
        * ``torque_std_nm``: time-weighted (trapezoid rule) standard deviation of ``tau_cmd``
          in the window, N m.
        * ``torque_chatter_nm_per_s``: ``sum_k |tau_cmd[k+1] - tau_cmd[k]|`` over consecutive
          samples in the window, divided by the window's duration (its last sample time minus
          its first), N m/s: the mean absolute change of the command per second. A sine of
          amplitude A and frequency f gives 4 A f.
        * ``torque_at_limit_fraction``: fraction of the window's time with any joint at
          ``|tau_cmd| >= (1 - TORQUE_AT_LIMIT_RTOL) * torque_limit`` (within 2 % of the
          limit; each sample held until the next); ``None`` without a limit.
        * ``time_at_limit_after_transient_s``: time with any joint within 2 % of the limit (as
          above) for ``t >= t[0] + transient_s``, s; ``None`` without a limit.
    :raises MetricsError: mismatched lengths or shapes, non-increasing ``t``, NaN or inf in an
        input, a window not shorter than the run, ``step_final`` without ``step_initial``, a
        zero step, non-positive bands or limits, a step without ``y`` or ``y_des``, a negative
        or non-finite ``torque_window_s``, a ``tau_cmd`` with other joints than ``tau``, a
        torque window of a single sample.
    """
    t = _series('t', t, None, (1,))
    n = t.shape[0]
    if n < 2:
        raise MetricsError(f't has {n} sample(s); a run needs at least 2')
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        k = int(np.flatnonzero(dt <= 0.0)[0])
        raise MetricsError(
            f't must be strictly increasing, but t[{k + 1}]={t[k + 1]!r} <= t[{k}]={t[k]!r}; '
            'sort the samples and drop duplicate stamps')
    e = _series('e', e, n, (1,))
    tau = _series('tau', tau, n, (1, 2))
    tau2 = tau.reshape(n, -1)
    if tau_cmd is None:
        cmd2 = tau2
    else:
        cmd2 = _series('tau_cmd', tau_cmd, n, (1, 2)).reshape(n, -1)
        if cmd2.shape[1] != tau2.shape[1]:
            raise MetricsError(
                f'tau_cmd has {cmd2.shape[1]} joint column(s) but tau has {tau2.shape[1]}; '
                'pass the command of the same joints as tau (or tau_cmd=None to use tau)')
    if y is not None:
        y = _series('y', y, n, (1,))
    if y_des is not None:
        y_des = _series('y_des', y_des, n, (1,))
        if y is None:
            y = y_des - e

    duration = float(t[-1] - t[0])
    transient_s, final_window_s, settle_band_percent, settle_band_abs_m, torque_window_s = \
        check_metric_options(duration, transient_s, final_window_s, settle_band_percent,
                             settle_band_abs_m, torque_window_s)

    step = None
    if step_final is not None:
        if step_initial is None:
            raise MetricsError(
                f'step_final={step_final!r} needs step_initial too (the start of the move, m, '
                "e.g. the trajectory's initial_value())")
        try:
            step_initial = float(step_initial)
            step_final = float(step_final)
        except (TypeError, ValueError):
            raise MetricsError(
                f'step_initial and step_final must be numbers (m), got {step_initial!r}, '
                f'{step_final!r}') from None
        step = step_final - step_initial
        if not math.isfinite(step) or step == 0.0:
            raise MetricsError(
                f'step_final - step_initial must be finite and non-zero, got {step!r} m; for '
                'tracking leave step_final at None and use settling_time_abs_s')
        if y is None:
            raise MetricsError(
                'overshoot and settling of a step need y (or y_des, giving y = y_des - e); '
                'pass one of them')

    abs_e = np.abs(e)
    after = t >= t[0] + transient_s
    final = t >= t[-1] - final_window_s
    window_start = torque_window_s
    window = t >= t[0] + torque_window_s
    if torque_window_s >= duration or np.count_nonzero(window) < 2:
        window_start = duration - final_window_s
        window = final
    if np.count_nonzero(window) < 2:
        raise MetricsError(
            f'the torque window (the last final_window_s={final_window_s:g} s) holds a single '
            'sample; lengthen final_window_s to cover at least one sample interval')

    out: dict[str, float | None] = dict.fromkeys(METRIC_KEYS)
    out['steady_state_error_m'] = _time_mean(t[final], abs_e[final])
    out['rms_error_m'] = math.sqrt(max(_time_mean(t[after], e[after] ** 2), 0.0))
    out['max_abs_error_m'] = float(abs_e.max())
    out['max_abs_error_after_transient_m'] = float(abs_e[after].max())
    out['final_abs_error_m'] = float(abs_e[-1])

    if step is not None:
        direction = math.copysign(1.0, step)
        overshoot = max(float(np.max(direction * (y - step_final))), 0.0)
        band = settle_band_percent / 100.0 * abs(step)
        out['overshoot_m'] = overshoot
        out['overshoot_percent'] = 100.0 * overshoot / abs(step)
        out['settle_band_m'] = band
        out['settling_time_s'] = _settling_time(t, np.abs(y - step_final), band)
    out['settling_time_abs_s'] = _settling_time(t, abs_e, settle_band_abs_m)
    out['settle_band_abs_m'] = settle_band_abs_m

    out['control_energy_n2m2s'] = _integral(t, np.sum(tau2 ** 2, axis=1))
    out['peak_torque_nm'] = float(np.max(np.abs(tau2)))
    if torque_limit is not None:
        try:
            limit = np.asarray(torque_limit, dtype=float)
        except (TypeError, ValueError):
            raise MetricsError(f'torque_limit must be a number (N m), got {torque_limit!r}') \
                from None
        if limit.ndim > 1 or (limit.ndim == 1 and limit.shape[0] != tau2.shape[1]):
            raise MetricsError(
                f'torque_limit must be a scalar or have one entry per joint '
                f'({tau2.shape[1]}), got shape {limit.shape}')
        if not np.all(np.isfinite(limit)) or np.any(limit <= 0.0):
            raise MetricsError(f'torque_limit must be finite and > 0 (N m), got {torque_limit!r}')
        saturated = np.any(np.abs(tau2) >= (1.0 - _SATURATION_RTOL) * limit, axis=1)
        time_sat = float(np.sum(dt[saturated[:-1]]))
        out['time_in_saturation_s'] = time_sat
        out['saturation_fraction'] = time_sat / duration
    out['duration_s'] = duration

    # Torque quality: the commanded torque over the window (a suffix of the samples).
    t_w, cmd_w = t[window], cmd2[window]
    span_w = float(t_w[-1] - t_w[0])
    out['torque_window_start_s'] = window_start
    # Deviations from the window's first sample first: the same spread, without the rounding
    # of a large mean (a constant command gives exactly 0).
    dev_w = cmd_w - cmd_w[0]
    out['torque_std_nm'] = max(
        math.sqrt(max(_time_mean(t_w, (x - _time_mean(t_w, x)) ** 2), 0.0)) for x in dev_w.T)
    out['torque_chatter_nm_per_s'] = float(np.max(np.sum(np.abs(np.diff(cmd_w, axis=0)),
                                                         axis=0))) / span_w
    if torque_limit is not None:
        at_limit = np.any(np.abs(cmd2) >= (1.0 - TORQUE_AT_LIMIT_RTOL) * limit, axis=1)[:-1]
        out['torque_at_limit_fraction'] = float(np.sum(dt[at_limit & window[:-1]])) / span_w
        out['time_at_limit_after_transient_s'] = float(np.sum(dt[at_limit & after[:-1]]))
    return out


# metric key, column header, scale from the metric's unit to the shown unit
_TABLE_COLUMNS: tuple[tuple[str, str, float], ...] = (
    ('steady_state_error_m', 'ss error (mm)', 1e3),
    ('rms_error_m', 'RMS error (mm)', 1e3),
    ('max_abs_error_m', 'max error (mm)', 1e3),
    ('max_abs_error_after_transient_m', 'max error after transient (mm)', 1e3),
    ('final_abs_error_m', 'final error (mm)', 1e3),
    ('overshoot_percent', 'overshoot (%)', 1.0),
    ('overshoot_m', 'overshoot (mm)', 1e3),
    ('settling_time_s', 'settling (s)', 1.0),
    ('settling_time_abs_s', 'settling abs (s)', 1.0),
    ('torque_std_nm', 'torque std (N m)', 1.0),
    ('torque_chatter_nm_per_s', 'chatter (N m/s)', 1.0),
    ('torque_at_limit_fraction', 'at limit (%)', 100.0),
    ('control_energy_n2m2s', 'energy (N^2 m^2 s)', 1.0),
    ('peak_torque_nm', 'peak torque (N m)', 1.0),
    ('time_in_saturation_s', 'saturated (s)', 1.0),
    ('saturation_fraction', 'saturated (%)', 100.0),
    ('duration_s', 'duration (s)', 1.0),
)


def _format_number(x: Any, scale: float = 1.0) -> str:
    """Three significant digits without exponents for 1e-3 <= |x| < 1e5; '-' for None."""
    if x is None:
        return '-'
    x = float(x) * scale
    if not math.isfinite(x):
        return str(x)
    if x == 0.0:
        return '0'
    ax = abs(x)
    if ax < 1e-3 or ax >= 1e5:
        return f'{x:.2e}'
    decimals = max(0, 2 - math.floor(math.log10(ax)))
    return f'{x:.{decimals}f}'


def _band_header(rows: Mapping[str, Mapping[str, Any]], key: str, header: str) -> str:
    """Put the settling band into the header when every row used the same one."""
    bands = {row[key] for row in rows.values() if row.get(key) is not None}
    if len(bands) != 1:
        return header
    return header.replace(' (s)', f' +-{float(bands.pop()) * 1e3:.3g} mm (s)')


# Columns computed on the torque-quality window (their header gets the window start).
_TORQUE_WINDOW_COLUMNS = ('torque_std_nm', 'torque_chatter_nm_per_s', 'torque_at_limit_fraction')


def _window_header(rows: Mapping[str, Mapping[str, Any]], header: str) -> str:
    """
    Put the torque-quality window start into the header when every row used the same one.

    ``'torque std (N m)'`` becomes ``'torque std t>10 s (N m)'``.
    """
    starts = {row['torque_window_start_s'] for row in rows.values()
              if row.get('torque_window_start_s') is not None}
    if len(starts) != 1:
        return header
    name, unit = header.rsplit(' (', 1)
    return f'{name} t>{float(starts.pop()):.4g} s ({unit}'


def summary_table(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """
    Markdown table comparing runs, one row per controller.

    :param rows: controller name -> metrics dict from :func:`compute_metrics` (missing keys
        and ``None`` values are shown as '-'). Rows keep the mapping's order.
    :returns: the table, columns in a fixed order with units in the headers; errors are shown
        in mm, the saturation and at-limit fractions in %. After the error, overshoot and
        settling columns come the torque quality of the command in its window (standard
        deviation, chatter, % of the window at the limit; the window start goes into the
        headers when every row used the same one, e.g. ``torque std t>10 s (N m)``), then the
        energy, peak torque and saturation of the applied torque over the whole run.
    """
    headers = ['controller']
    for key, header, _ in _TABLE_COLUMNS:
        if key == 'settling_time_s':
            header = _band_header(rows, 'settle_band_m', header)
        elif key == 'settling_time_abs_s':
            header = _band_header(rows, 'settle_band_abs_m', header)
        elif key in _TORQUE_WINDOW_COLUMNS:
            header = _window_header(rows, header)
        headers.append(header)
    body = []
    for name, metrics in rows.items():
        cells = [str(name).replace('|', '\\|')]
        cells += [_format_number(metrics.get(key), scale) for key, _, scale in _TABLE_COLUMNS]
        body.append(cells)
    widths = [max(len(row[i]) for row in [headers] + body) for i in range(len(headers))]

    def line(cells: list[str]) -> str:
        padded = [cells[0].ljust(widths[0])]
        padded += [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]
        return '| ' + ' | '.join(padded) + ' |'

    rule = '|' + '|'.join(['-' * (widths[0] + 2)] + ['-' * (w + 1) + ':' for w in widths[1:]])
    return '\n'.join([line(headers), rule + '|'] + [line(cells) for cells in body]) + '\n'
