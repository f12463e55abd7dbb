"""
PNG figures of closed-loop runs, in the style of the paper's Figs. 6-9.

Input columns are 1-D numpy arrays of equal length keyed by the names the simulation logs:
``'t'`` (s), ``'y'``, ``'y_des'``, ``'e'`` (m; ``'e_true'`` is drawn instead where given),
``'de'`` (m/s), ``'dde'`` (m/s^2),
``'tau_cmd'``, ``'tau_applied'`` (N m; shape (N, a) for several active joints is allowed),
``'D1'``, ``'D2'``, ``'kI_eff'``, ``'kD_eff'``, ``'kt'`` (dimensionless or gains),
``'tau_hat'``, ``'integral_cmd'`` (task force, N), ``'integral'`` (m s), ``'ja_eff'``.
Missing columns and all-NaN columns (e.g. ``D1`` of a non-fuzzy controller) are skipped.

Torque is drawn with thin lines, and :func:`plot_controller` and :func:`plot_error_and_torque`
add a panel that zooms on a short stretch of it (:data:`ZOOM_S`, from the start of the
torque-quality window of :func:`fmtej_controller.metrics.compute_metrics`) with a marker at
every sample: a command that chatters from sample to sample shows as individual swings there,
where the full-run panel can only show a solid band.

The figures are drawn on :class:`matplotlib.figure.Figure` objects and written with the Agg
renderer, without pyplot: nothing here needs a display, opens a window, or changes the
backend of the process that imports it, and figures are freed when the function returns.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator, Mapping

import matplotlib
from matplotlib.axes import Axes
from matplotlib.figure import Figure
import numpy as np

__all__ = ['PlotError', 'plot_controller', 'plot_error_and_torque', 'plot_fuzzy_internals',
           'TORQUE_WINDOW_S', 'ZOOM_S', 'zoom_window']

DPI = 110
_STYLE = {
    'font.size': 10,
    'axes.titlesize': 11,
    'axes.labelsize': 10,
    'legend.fontsize': 9,
    'xtick.labelsize': 9,
    'ytick.labelsize': 9,
    'axes.grid': True,
    'grid.alpha': 0.3,
    'lines.linewidth': 1.3,
}
_PALETTE = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:purple', 'tab:brown',
            'tab:pink', 'tab:olive', 'tab:cyan', 'tab:gray')
_NO_DATA = 'not recorded for this run'

ZOOM_S = 0.5              # s, default length of the torque zoom panel
TORQUE_WINDOW_S = 10.0    # s after t[0], default zoom start: compute_metrics' torque window
_TORQUE_LINEWIDTH = 0.8   # full-run torque lines, thin so that chatter does not fill a band
_ZOOM_STYLE = {'linewidth': 0.6, 'marker': '.', 'markersize': 3.0}   # every sample marked

Columns = Mapping[str, Any]


class PlotError(ValueError):
    """The columns given to a plot function cannot be drawn."""


def _time(columns: Columns, who: str) -> np.ndarray:
    """Return the ``'t'`` column (N,), s, or raise :class:`PlotError`."""
    if 't' not in columns:
        raise PlotError(f'{who}: the columns need a time column "t" (s); got {sorted(columns)}')
    t = np.asarray(columns['t'], dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise PlotError(f'{who}: "t" must be a non-empty 1-D array, got shape {t.shape}')
    return t


def _column(columns: Columns, key: str, n: int, who: str) -> np.ndarray | None:
    """Return column ``key`` as shape (N,) or (N, k), or ``None`` if missing or all NaN."""
    if key not in columns or columns[key] is None:
        return None
    x = np.asarray(columns[key], dtype=float)
    if x.size == 0 or not np.isfinite(x).any():
        return None
    if x.ndim not in (1, 2) or x.shape[0] != n:
        raise PlotError(
            f'{who}: column "{key}" has shape {x.shape}, but "t" has {n} samples; log every '
            'column at every sample (NaN where not defined)')
    return x


def _lines(x: np.ndarray, label: str) -> Iterator[tuple[np.ndarray, str]]:
    """Split a (N,) or (N, k) array into labelled 1-D series."""
    if x.ndim == 1:
        yield x, label
        return
    for j in range(x.shape[1]):
        if np.isfinite(x[:, j]).any():
            yield x[:, j], f'{label} (joint {j + 1})' if x.shape[1] > 1 else label


def _finish(ax: Axes, ylabel: str, drawn: bool, *, legend: bool = True) -> None:
    """Label an axis, add the legend, or say that there was nothing to draw."""
    ax.set_ylabel(ylabel)
    if not drawn:
        ax.text(0.5, 0.5, _NO_DATA, transform=ax.transAxes, ha='center', va='center',
                color='0.4')
    elif legend:
        ax.legend(loc='best', framealpha=0.8)


def _error(columns: Columns, n: int, who: str) -> np.ndarray | None:
    """
    Return the task error to draw (m).

    The true one (``e_true``, offline runs) where it was logged, else the controller's ``e``, else
    ``y_des - y``.
    """
    for key in ('e_true', 'e'):
        e = _column(columns, key, n, who)
        if e is not None:
            return e
    y, y_des = _column(columns, 'y', n, who), _column(columns, 'y_des', n, who)
    return y_des - y if y is not None and y_des is not None else None


def _torque(columns: Columns, n: int, who: str) -> tuple[np.ndarray | None, str]:
    """Return the applied torque if logged, else the command, with which one it is."""
    tau = _column(columns, 'tau_applied', n, who)
    if tau is not None:
        return tau, 'applied'
    return _column(columns, 'tau_cmd', n, who), 'commanded'


def _save(fig: Figure, out_path: str | Path) -> Path:
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=DPI)
    return out_path


def _new_figure(rows: int, height: float, *, zoom: bool = False) -> tuple[Figure, list[Axes]]:
    """
    Make a figure of ``rows`` panels over a shared time axis.

    With ``zoom`` it has one more below them with a time axis of its own.
    """
    fig = Figure(figsize=(9.0, height), layout='constrained')
    if not zoom:
        axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
        return fig, list(axes)
    axes = list(fig.subplots(rows + 1, 1, squeeze=False)[:, 0])
    for ax in axes[1:rows]:
        ax.sharex(axes[0])
    for ax in axes[:rows - 1]:
        ax.tick_params(labelbottom=False)
    return fig, axes


def zoom_window(t_first: float, t_last: float, torque_window_s: float | None = TORQUE_WINDOW_S,
                zoom_s: float = ZOOM_S) -> tuple[float, float]:
    """
    Return the time span of the torque zoom panel, s.

    :param t_first: first sample time of the run(s), s.
    :param t_last: last sample time, s.
    :param torque_window_s: start of the torque-quality window, s after ``t_first``; the zoom
        starts there when that is inside the run, else (or with ``None``) at the middle of the
        run. A zoom that would pass the end of the run is moved back to end with it.
    :param zoom_s: length of the zoom, s (> 0); a run shorter than it is shown whole.
    :returns: ``(start, end)``, s, with ``t_first <= start < end <= t_last`` (``start == end``
        only for a single sample).
    """
    if not zoom_s > 0.0:
        raise PlotError(f'zoom_s must be > 0 (s), got {zoom_s!r}')
    span = t_last - t_first
    if torque_window_s is not None and 0.0 <= torque_window_s < span:
        start = t_first + torque_window_s
    else:
        start = t_first + 0.5 * span
    start = max(t_first, min(start, t_last - zoom_s))
    return start, min(start + zoom_s, t_last)


def _zoom_rows(t: np.ndarray, start: float, end: float) -> slice:
    """Rows of ``t`` inside ``[start, end]`` and one either side, so lines reach the edges."""
    first = max(int(np.searchsorted(t, start, side='left')) - 1, 0)
    last = min(int(np.searchsorted(t, end, side='right')) + 1, t.size)
    return slice(first, last)


def _zoom_title(start: float, end: float) -> str:
    return f'torque zoom: t = {start:.4g} .. {end:.4g} s (shaded above), a marker per sample'


def plot_error_and_torque(runs: Mapping[str, Columns], out_path: str | Path, title: str, *,
                          torque_limit: float | None = None,
                          torque_window_s: float | None = TORQUE_WINDOW_S,
                          zoom_s: float = ZOOM_S) -> Path:
    """
    Compare controllers as in Figs. 6-7.

    Panels: task error, output against reference, torque, and a zoom on the torque.

    :param runs: controller name -> columns (see the module docstring); drawn in this order.
    :param out_path: PNG file to write (parent folders are created).
    :param title: figure title, e.g. the scenario name.
    :param torque_limit: actuator limit, N m, drawn as dotted lines if given.
    :param torque_window_s: start of the torque zoom, s after the earliest first sample of
        the runs (the torque-quality window of the metrics); see :func:`zoom_window`.
    :param zoom_s: length of the torque zoom, s.
    :returns: ``out_path`` as a :class:`~pathlib.Path`.
    """
    if not runs:
        raise PlotError('plot_error_and_torque: runs is empty; pass at least one controller')
    times = {name: _time(columns, name) for name, columns in runs.items()}
    start, end = zoom_window(min(float(t[0]) for t in times.values()),
                             max(float(t[-1]) for t in times.values()), torque_window_s, zoom_s)
    with matplotlib.rc_context(_STYLE):
        fig, (ax_e, ax_y, ax_tau, ax_zoom) = _new_figure(3, 10.5, zoom=True)
        drawn = {'e': False, 'y': False, 'tau': False}
        y_des_drawn = False
        for i, (name, columns) in enumerate(runs.items()):
            color = _PALETTE[i % len(_PALETTE)]
            t = times[name]
            n = t.size
            e = _error(columns, n, name)
            y = _column(columns, 'y', n, name)
            y_des = _column(columns, 'y_des', n, name)
            if e is not None:
                ax_e.plot(t, 1e3 * e, color=color, label=name)
                drawn['e'] = True
            if y_des is not None and not y_des_drawn:
                ax_y.plot(t, y_des, color='black', linestyle='--', linewidth=1.1,
                          label='$y_d$ (reference)')
                y_des_drawn = drawn['y'] = True
            if y is not None:
                ax_y.plot(t, y, color=color, label=name)
                drawn['y'] = True
            tau, kind = _torque(columns, n, name)
            if tau is not None:
                label = name if kind == 'applied' else f'{name} ({kind})'
                rows = _zoom_rows(t, start, end)
                for series, lab in _lines(tau, label):
                    ax_tau.plot(t, series, color=color, linewidth=_TORQUE_LINEWIDTH, label=lab)
                    ax_zoom.plot(t[rows], series[rows], color=color, label=lab, **_ZOOM_STYLE)
                    drawn['tau'] = True
        if torque_limit is not None:
            for sign in (1.0, -1.0):
                ax_tau.axhline(sign * torque_limit, color='0.3', linestyle=':', linewidth=1.0)
        ax_tau.axvspan(start, end, color='0.8', alpha=0.6, linewidth=0.0, zorder=0)
        ax_e.axhline(0.0, color='0.5', linewidth=0.8)
        ax_e.set_title('task error $e = y_d - y$')
        _finish(ax_e, '$e$ (mm)', drawn['e'])
        ax_y.set_title('end-effector $y$ and reference')
        _finish(ax_y, '$y$ (m)', drawn['y'])
        ax_tau.set_title('applied joint torque' + (f' (limit $\\pm${torque_limit:g} N m)'
                                                   if torque_limit is not None else ''))
        _finish(ax_tau, r'$\tau$ (N m)', drawn['tau'])
        ax_tau.set_xlabel('time (s)')
        if end > start:
            ax_zoom.set_xlim(start, end)
        ax_zoom.set_title(_zoom_title(start, end))
        _finish(ax_zoom, r'$\tau$ (N m)', drawn['tau'], legend=False)
        ax_zoom.set_xlabel('time (s)')
        fig.suptitle(title, fontsize=12)
        return _save(fig, out_path)


def plot_fuzzy_internals(columns: Columns, out_path: str | Path, title: str) -> Path:
    """
    Fuzzy internals of one controller as in Figs. 8-9.

    Panels: error rate ``e'`` (m/s); error acceleration ``e''`` (m/s^2); fuzzy outputs ``D1``
    (integrator, eq. 13) and ``D2`` (damping); the integral command ``kI~ * int e dt``
    (column ``'integral_cmd'``) with the total task force ``tau_hat`` (N).

    :param columns: one controller's columns (see the module docstring).
    :param out_path: PNG file to write (parent folders are created).
    :param title: figure title, e.g. controller and scenario.
    :returns: ``out_path`` as a :class:`~pathlib.Path`.
    """
    who = 'plot_fuzzy_internals'
    t = _time(columns, who)
    n = t.size
    with matplotlib.rc_context(_STYLE):
        fig, (ax_de, ax_dde, ax_d, ax_f) = _new_figure(4, 9.5)
        panels = (
            (ax_de, "error rate $e'$", "$e'$ (m/s)", (('de', "$e'$", 'tab:blue'),)),
            (ax_dde, "error acceleration $e''$", "$e''$ (m/s$^2$)",
             (('dde', "$e''$", 'tab:orange'),)),
            (ax_d, r'fuzzy outputs: $\Delta_1$ (integrator), $\Delta_2$ (damping)',
             r'$\Delta$ (-)', (('D1', r'$\Delta_1$', 'tab:green'),
                               ('D2', r'$\Delta_2$', 'tab:purple'))),
            (ax_f, 'task-space force', r'force (N)',
             (('integral_cmd', r'integral command $\tilde{k}_I \int e\,dt$', 'tab:red'),
              ('tau_hat', r'total task force $\hat{\tau}$', 'black'))),
        )
        for ax, panel_title, ylabel, series in panels:
            drawn = False
            for key, label, color in series:
                x = _column(columns, key, n, who)
                if x is None:
                    continue
                for line, lab in _lines(x, label):
                    ax.plot(t, line, color=color, label=lab)
                    drawn = True
            ax.set_title(panel_title)
            _finish(ax, ylabel, drawn, legend=len(series) > 1)
        ax_f.set_xlabel('time (s)')
        fig.suptitle(title, fontsize=12)
        return _save(fig, out_path)


def plot_controller(columns: Columns, out_dir: str | Path, name: str, title: str, *,
                    torque_window_s: float | None = TORQUE_WINDOW_S,
                    zoom_s: float = ZOOM_S) -> Path:
    """
    One controller's run: ``y`` against ``y_des``, the error, and the torques.

    With a zoom on the torques.

    :param columns: the controller's columns (see the module docstring).
    :param out_dir: folder to write ``plot.png`` into (created if missing).
    :param name: controller name for the legend.
    :param title: figure title, e.g. controller and scenario.
    :param torque_window_s: start of the torque zoom, s after ``t[0]`` (the torque-quality
        window of the metrics); see :func:`zoom_window`.
    :param zoom_s: length of the torque zoom, s.
    :returns: the path of ``out_dir/plot.png``.
    """
    t = _time(columns, name)
    n = t.size
    start, end = zoom_window(float(t[0]), float(t[-1]), torque_window_s, zoom_s)
    rows = _zoom_rows(t, start, end)
    with matplotlib.rc_context(_STYLE):
        fig, (ax_y, ax_e, ax_tau, ax_zoom) = _new_figure(3, 10.0, zoom=True)
        y = _column(columns, 'y', n, name)
        y_des = _column(columns, 'y_des', n, name)
        e = _error(columns, n, name)
        if y_des is not None:
            ax_y.plot(t, y_des, color='black', linestyle='--', linewidth=1.1,
                      label='$y_d$ (reference)')
        if y is not None:
            ax_y.plot(t, y, color='tab:blue', label=f'$y$ ({name})')
        ax_y.set_title('end-effector $y$ and reference')
        _finish(ax_y, '$y$ (m)', y is not None or y_des is not None)
        if e is not None:
            ax_e.axhline(0.0, color='0.5', linewidth=0.8)
            ax_e.plot(t, 1e3 * e, color='tab:blue', label=name)
        ax_e.set_title('task error $e = y_d - y$')
        _finish(ax_e, '$e$ (mm)', e is not None, legend=False)
        drawn = False
        # Thin lines, the command under the applied torque: where they differ the command
        # shows; a chattering command is resolved sample by sample in the zoom below.
        for key, label, color, width in (('tau_cmd', 'commanded', 'tab:orange', 0.8),
                                         ('tau_applied', 'applied', 'tab:blue', 0.6)):
            tau = _column(columns, key, n, name)
            if tau is None:
                continue
            for line, lab in _lines(tau, label):
                ax_tau.plot(t, line, color=color, linewidth=width, label=lab)
                ax_zoom.plot(t[rows], line[rows], color=color, label=lab, **_ZOOM_STYLE)
                drawn = True
        ax_tau.axvspan(start, end, color='0.8', alpha=0.6, linewidth=0.0, zorder=0)
        ax_tau.set_title('joint torque')
        _finish(ax_tau, r'$\tau$ (N m)', drawn)
        ax_tau.set_xlabel('time (s)')
        if end > start:
            ax_zoom.set_xlim(start, end)
        ax_zoom.set_title(_zoom_title(start, end))
        _finish(ax_zoom, r'$\tau$ (N m)', drawn)
        ax_zoom.set_xlabel('time (s)')
        fig.suptitle(title, fontsize=12)
        return _save(fig, Path(out_dir) / 'plot.png')
