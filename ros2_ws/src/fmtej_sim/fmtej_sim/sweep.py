"""
``fmtej-sweep``: closed loops over a grid or a sample of scenario fields (issue #16, item 3).

Each ``--vary FIELD=VALUES`` names a scenario field as ``--set`` does (``plant.coulomb``,
``plant.elbow_latency_s``, ``seed``, ``controller.e_max``, ...) and its values: a YAML list
(``[0.02,0.05,0.1]``) or ``lo:hi:n`` (n points from lo to hi). Without ``--samples`` the runs
are the grid of every combination; with ``--samples N --seed S`` they are N points of a Latin
hypercube, reproducible from S: over lo..hi of a ``lo:hi:n`` field, over the choices of a
list. Every run is one offline closed loop of each ``--controllers`` name: compiled
(:mod:`fmtej_sim.batch`, ``--engine compiled``, the default) where the compiled loop covers
it, else (and with ``--engine python``) the Python reference path
(:func:`fmtej_sim.experiment.simulate`); the two give the same metrics to rounding. The runs
go in chunks of ``--chunk`` to ``--jobs`` local processes, or with ``--scheduler
tcp://HOST:8786`` to a Dask cluster (``dask.distributed``; docs/performance.md): the same
chunks, the same results.

Writes ``OUT/runs.csv`` and ``OUT/runs.parquet`` (the same table: one row per run, the run
number, the controller, each varied value, then every metric of metrics.json),
``OUT/summary.md`` (the robustness score of each
controller: the fraction of its runs inside the spec, in the style of the double_pendulum
benchmark's robustness score) and plots: a heat map of the steady-state error over two varied
fields, or a robustness curve over one. The spec (``--spec-error-mm``, ``--spec-torque-std``)
and the rule: steady-state error and torque std after the transient within their bounds, and
the task never lost at a singular effective Jacobian (no step with |det Ja~| below ja_min).
"""

import argparse
from collections.abc import Callable, Mapping, Sequence
import copy
import csv
import itertools
import json
import math
import os
from pathlib import Path
import sys
import time
from typing import Any

from fmtej_sim.progress import bar as progress_bar, enable as enable_progress
from fmtej_sim.runs import ENGINES, execute
from fmtej_sim.scenario import (apply_override, load_scenario, load_yaml, parse,
                                ScenarioError)
import numpy as np

Point = dict[str, Any]


class SweepError(ValueError):
    """A --vary or spec that cannot be swept; the message names the field."""


def parse_vary(text: str) -> tuple[str, list[Any], tuple[float, float] | None]:
    """
    Return (field, grid values, (lo, hi) range or None) of one ``--vary FIELD=VALUES``.

    The range is what a Latin hypercube samples: lo..hi of ``lo:hi:n``; a list has none (its
    entries are choices, sampled by index).
    """
    field, sep, values = text.partition('=')
    field = field.strip()
    if not sep or not field or not values.strip():
        raise SweepError(f'--vary needs FIELD=VALUES (a YAML list or lo:hi:n), got {text!r}')
    if ':' in values and not values.strip().startswith('['):
        parts = values.split(':')
        try:
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        except (IndexError, ValueError):
            raise SweepError(f'--vary {field}: {values!r} is not lo:hi:n (numbers, n an '
                             'integer)') from None
        if len(parts) != 3 or n < 1 or not (math.isfinite(lo) and math.isfinite(hi)):
            raise SweepError(f'--vary {field}: {values!r} is not lo:hi:n with n >= 1')
        grid = [float(v) for v in np.linspace(lo, hi, n)]
        return field, grid, (lo, hi)
    try:
        grid = load_yaml(values, f'--vary {field}')
    except ScenarioError as exc:
        raise SweepError(str(exc)) from None
    if not isinstance(grid, list) or not grid:
        raise SweepError(f'--vary {field}: {values!r} is not a non-empty YAML list or lo:hi:n')
    return field, grid, None


def latin_hypercube(ranges: Sequence[tuple[float, float] | int], samples: int,
                    seed: int) -> list[list[Any]]:
    """
    Return ``samples`` points of a Latin hypercube, one coordinate per range.

    A (lo, hi) range gives floats, each of its ``samples`` strata hit once; an int k gives
    indices 0..k-1 spread the same way (a list of choices).
    """
    rng = np.random.default_rng(seed)
    columns: list[list[Any]] = []
    for r in ranges:
        u = (rng.permutation(samples) + rng.uniform(0.0, 1.0, samples)) / samples
        if isinstance(r, int):
            columns.append([int(min(r - 1, math.floor(v * r))) for v in u])
        else:
            columns.append([float(r[0] + v * (r[1] - r[0])) for v in u])
    return [list(row) for row in zip(*columns)]


def sweep_points(varies: Sequence[tuple[str, list[Any], tuple[float, float] | None]],
                 samples: int | None = None, seed: int = 0) -> list[Point]:
    """Return the runs' {field: value}: the grid, or ``samples`` Latin-hypercube points."""
    fields = [f for f, _, _ in varies]
    if len(set(fields)) != len(fields):
        raise SweepError(f'a field is varied twice: {fields}')
    if samples is None:
        return [dict(zip(fields, combo)) for combo in itertools.product(*[g for _, g, _ in
                                                                          varies])]
    if samples < 1:
        raise SweepError(f'--samples must be >= 1, got {samples}')
    ranges = [r if r is not None else len(g) for _, g, r in varies]
    rows = latin_hypercube(ranges, samples, seed)
    return [{f: (g[v] if r is None else v) for (f, g, r), v in zip(varies, row)}
            for row in rows]


def scenario_for(base: Mapping[str, Any], point: Mapping[str, Any]) -> Any:
    """
    Return the parsed scenario of ``base`` with the point's fields set.

    A bad field raises the ScenarioError that names it.
    """
    scenario = copy.deepcopy(dict(base))
    for field, value in point.items():
        apply_override(scenario, f'{field}={json.dumps(value)}')
    return parse(scenario)


def check_fields(base: Mapping[str, Any], point: Point) -> None:
    """Refuse a point whose fields the scenario does not take, naming the field."""
    for field, value in point.items():
        try:
            scenario_for(base, {field: value})
        except ScenarioError as exc:
            raise SweepError(f'--vary {field}: {exc}') from None


def task_kept(metrics: Mapping[str, Any]) -> bool:
    """
    Return whether the law never met a singular effective Jacobian.

    No step with |det Ja~| below the law's ja_min (``degenerate_fraction``: the accumulators
    froze there, the task was lost for that time).
    """
    degenerate = metrics.get('degenerate_fraction')
    return degenerate is None or not degenerate > 0.0


def within_spec(metrics: Mapping[str, Any], error_m: float, torque_std_nm: float) -> bool:
    """Return whether a run is inside the spec: error, torque quality, the task kept."""
    ss, std = metrics['steady_state_error_m'], metrics['torque_std_nm']
    return (math.isfinite(ss) and ss <= error_m and math.isfinite(std) and std <= torque_std_nm
            and task_kept(metrics))


def runs_table(rows: Sequence[Mapping[str, Any]], fields: Sequence[str]
               ) -> tuple[list[str], list[list[Any]]]:
    """
    Return the runs table: the header and one row per run.

    Run, controller, the varied fields (a value that is not a number as JSON), the metrics
    (sorted; None where a run has none), within_spec (0 or 1).
    """
    metric_keys = sorted({k for r in rows for k in r['metrics']})
    header = ['run', 'controller', *fields, *metric_keys, 'within_spec']
    table = [[r['run'], r['controller'],
              *[json.dumps(r['point'][f]) if not isinstance(r['point'][f], (int, float))
                else r['point'][f] for f in fields],
              *[r['metrics'].get(k) for k in metric_keys], int(r['within_spec'])]
             for r in rows]
    return header, table


def write_runs(path: Path, rows: Sequence[Mapping[str, Any]], fields: Sequence[str]) -> None:
    """Write runs.csv (None as an empty cell) and, beside it, runs.parquet."""
    header, table = runs_table(rows, fields)
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows([['' if v is None else v for v in row] for row in table])
    import pyarrow as pa
    import pyarrow.parquet as pq
    columns = {}
    for c, name in enumerate(header):
        values = [row[c] for row in table]
        if all(isinstance(v, str) for v in values):
            columns[name] = pa.array(values, pa.string())
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in values):
            columns[name] = pa.array(values, pa.int64())
        else:
            columns[name] = pa.array([None if v is None else float(v) for v in values],
                                     pa.float64())
    pq.write_table(pa.table(columns), path.with_suffix('.parquet'))


def plot_axis(rows: Sequence[Mapping[str, Any]], field: str) -> tuple[str, list[float]] | None:
    """
    Return (label, value per row) of a varied field for a plot axis, or None.

    A number is itself; a list of numbers (a per-joint field such as ``plant.coulomb``) is
    its first component that changes between the runs, labelled ``field[k]``.
    """
    values = [r['point'][field] for r in rows]

    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if all(number(v) for v in values):
        return field, [float(v) for v in values]
    if all(isinstance(v, list) and v and all(number(c) for c in v) for v in values):
        width = min(len(v) for v in values)
        for k in range(width):
            if len({v[k] for v in values}) > 1:
                return f'{field}[{k}]', [float(v[k]) for v in values]
    return None


def _plots(out: Path, rows: Sequence[Mapping[str, Any]], fields: Sequence[str],
           controllers: Sequence[str]) -> list[str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    made = []
    for name in controllers:
        mine = [r for r in rows if r['controller'] == name]
        ss = np.array([r['metrics']['steady_state_error_m'] * 1e3 for r in mine])
        axes = [a for a in (plot_axis(mine, f) for f in fields) if a is not None]
        if len(axes) >= 2:
            (fx, x), (fy, y) = axes[0], axes[1]
            x, y = np.array(x), np.array(y)
            fig, ax = plt.subplots(figsize=(6, 4.5))
            sc = ax.scatter(x, y, c=np.log10(np.maximum(ss, 1e-6)), cmap='viridis', s=80,
                            marker='s')
            fig.colorbar(sc, ax=ax, label='log10 steady-state error (mm)')
            ax.set_xlabel(fx)
            ax.set_ylabel(fy)
        elif axes:
            fx, x = axes[0][0], np.array(axes[0][1])
            order = np.argsort(x)
            fig, ax = plt.subplots(figsize=(6, 4))
            ax.semilogy(x[order], np.maximum(ss[order], 1e-6), 'o-')
            ax.set_xlabel(fx)
            ax.set_ylabel('steady-state error (mm)')
        else:
            continue
        ax.set_title(f'{name}: {len(mine)} runs')
        fig.tight_layout()
        name_png = f'{name}_steady_state_error.png'
        fig.savefig(out / name_png, dpi=110)
        plt.close(fig)
        made.append(name_png)
    return made


def run_sweep(base: Mapping[str, Any], controllers: Sequence[str], points: Sequence[Point],
              out: Path, jobs: int = 1, error_m: float = 1e-3, torque_std_nm: float = 0.05,
              plots: bool = True, log: Callable[[str], object] = print, scheduler: Any = None,
              chunk: int = 16, engine: str = 'compiled') -> list[dict[str, Any]]:
    """
    Run every point with every controller; write runs.csv, summary.md and plots.

    Return the rows (run, controller, point, metrics, within_spec).
    """
    if not points:
        raise SweepError('nothing to sweep: give at least one --vary')
    check_fields(base, points[0])
    out.mkdir(parents=True, exist_ok=True)
    tasks = [((k, name), name, scenario_for(base, point))
             for k, point in enumerate(points) for name in controllers]
    start = time.perf_counter()
    where = f'Dask at {scheduler}' if scheduler is not None else f'{jobs} process(es)'
    log(f'fmtej-sweep: {len(points)} points x {len(controllers)} controllers = {len(tasks)} '
        f'runs on {where}')
    duration = float(base['duration'])
    with progress_bar(len(tasks) * duration, 'fmtej-sweep') as tick:
        results = execute(tasks, jobs, scheduler, chunk,
                          None if tick is None else lambda n: tick(n * duration), engine)
    wall = time.perf_counter() - start
    rows: list[dict[str, Any]] = []
    for k, point in enumerate(points):
        for name in controllers:
            metrics = results[(k, name)]
            rows.append({'run': k, 'controller': name, 'point': point, 'metrics': metrics,
                         'within_spec': within_spec(metrics, error_m, torque_std_nm)})
    fields = list(points[0])
    compiled = sum(r['metrics'].get('engine') == 'compiled' for r in rows)
    write_runs(out / 'runs.csv', rows, fields)
    made = _plots(out, rows, fields, controllers) if plots else []
    lines = [f'# fmtej-sweep: {base.get("name", "scenario")}', '',
             f'{len(points)} points of {", ".join(fields)}; {len(tasks)} closed loops of '
             f'{duration:g} s in {wall:.1f} s of wall time on {where} ({compiled} of them on the '
             'compiled loop, the rest on the Python one).', '',
             f'Spec: steady-state error <= {error_m * 1e3:g} mm, torque std after the '
             f'transient <= {torque_std_nm:g} N m, the task never lost at a singular Ja~ '
             '(no step with |det Ja~| below ja_min).', '',
             '| controller | robustness score (runs within spec) | median steady-state error '
             '(mm) | worst (mm) | median torque std (N m) |', '|---|---|---|---|---|']
    for name in controllers:
        mine = [r for r in rows if r['controller'] == name]
        ss = np.array([r['metrics']['steady_state_error_m'] for r in mine]) * 1e3
        std = np.array([r['metrics']['torque_std_nm'] for r in mine])
        score = sum(r['within_spec'] for r in mine) / len(mine)
        lines.append(f'| {name} | {score:.3f} ({sum(r["within_spec"] for r in mine)}/'
                     f'{len(mine)}) | {np.median(ss):.3f} | {np.max(ss):.3f} | '
                     f'{np.median(std):.4f} |')
    lines += [''] + [f'![{m}]({m})' for m in made]
    (out / 'summary.md').write_text('\n'.join(lines) + '\n')
    log('\n'.join(lines[6:6 + 2 + len(controllers)]))
    log(f'fmtej-sweep: runs.csv, summary.md and {len(made)} plots in {out}')
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    parser = argparse.ArgumentParser(prog='fmtej-sweep',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--scenario', default='case2')
    parser.add_argument('--controllers', default='fmtej_rig',
                        help='comma-separated controller names')
    parser.add_argument('--vary', action='append', default=[], metavar='FIELD=VALUES',
                        help='a scenario field and its values: a YAML list or lo:hi:n')
    parser.add_argument('--set', action='append', default=[], dest='overrides',
                        metavar='KEY=VALUE', help='a scenario field fixed for every run')
    parser.add_argument('--samples', type=int, help='Latin-hypercube points instead of the '
                        'grid')
    parser.add_argument('--seed', type=int, default=0, help='of the Latin hypercube')
    parser.add_argument('--duration', type=float, help='simulated time of each run (s)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='local worker processes (without --scheduler)')
    parser.add_argument('--scheduler', metavar='tcp://HOST:8786',
                        help='a Dask scheduler to send the chunks to instead')
    parser.add_argument('--chunk', type=int, default=16, help='runs per task')
    parser.add_argument('--engine', choices=ENGINES, default='compiled',
                        help='compiled (where it covers the run) or python, the reference')
    parser.add_argument('--spec-error-mm', type=float, default=1.0)
    parser.add_argument('--spec-torque-std', type=float, default=0.05, help='N m')
    parser.add_argument('--no-plots', action='store_true')
    parser.add_argument('--out', default='results/sweep')
    args = parser.parse_args(argv)
    enable_progress()
    try:
        if args.jobs < 1 or args.chunk < 1:
            raise SweepError('--jobs and --chunk must be >= 1')
        base = load_scenario(args.scenario)
        for assignment in args.overrides:
            apply_override(base, assignment)
        if args.duration is not None:
            base['duration'] = args.duration
        controllers = [c.strip() for c in args.controllers.split(',') if c.strip()]
        points = sweep_points([parse_vary(v) for v in args.vary], args.samples, args.seed)
        base['controllers'] = controllers
        parse(base)
        run_sweep(base, controllers, points, Path(args.out), args.jobs,
                  args.spec_error_mm * 1e-3, args.spec_torque_std, not args.no_plots,
                  scheduler=args.scheduler, chunk=args.chunk, engine=args.engine)
    except (SweepError, ScenarioError) as exc:
        print(f'fmtej-sweep: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
