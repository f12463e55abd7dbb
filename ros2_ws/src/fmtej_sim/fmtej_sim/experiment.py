"""
Offline closed-loop experiments: ``fmtej-experiment``.

One loop, :func:`run_closed_loop`, steps the simulated plant and a
:class:`fmtej_controller.laws.TaskSpaceController` at the control period: measure, compute,
apply the command with a zero-order hold for one period. The plant node and the rig run the
same controller object, so what this measures is what they run.

For every controller it writes ``DIR/<controller>/timeseries.csv``, ``metrics.json`` and
``plot.png`` (plus ``fuzzy_internals.png`` where the law has fuzzy internals), and
``DIR/error_torque.png`` and ``DIR/summary.md`` for all of them together.
"""

import argparse
from collections.abc import Callable, Iterable, Mapping, Sequence
import csv
import gc
import json
import math
from pathlib import Path
import sys
import time
from typing import Any

from fmtej_controller.arm import kinematics_lists, PlanarArm
from fmtej_controller.laws import ControlOutput, INTERNAL_NAMES
from fmtej_controller.metrics import compute_metrics, summary_table
from fmtej_controller.registry import CONTROLLER_NAMES
from fmtej_controller.sampling import at_stamp_resolution, SampledController
from fmtej_controller.trajectories import TaskTrajectory
from fmtej_sim.loop import SensorLoop
from fmtej_sim.plant import Plant, PlantDiverged, PlantParams
from fmtej_sim.presets import loop_names
from fmtej_sim.progress import bar as progress_bar, enable as enable_progress
from fmtej_sim.scenario import (apply_override, builtin_names, load_scenario, parse, Scenario,
                                ScenarioError)
import numpy as np


def _suffixes(names, count):
    return [''] if count == 1 else [f'_{name}' for name in names]


def run_closed_loop(params: PlantParams, controller: Any, trajectory: TaskTrajectory,
                    q0: Sequence[float], qd0: Sequence[float], dt: float, duration: float,
                    seed: int = 0, progress: Callable[[float], Any] | None = None
                    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """
    Simulate one closed loop and return its time series as numpy columns.

    The loop is the rig's (:class:`fmtej_sim.loop.SensorLoop`, from the timing fields of
    ``params``): at each control tick k dt the controller takes the samples delivered by then;
    when a fresh sample of the active joints (a new stamp) has come and every joint has been
    heard from, the law steps once on the newest samples, over the time between the two
    shoulder stamps it differences (:func:`fmtej_controller.sampling.step_dt`), and its
    command acts after the actuation delay; otherwise the last command stands. That is the
    controller node's rule (``fresh_samples_only``). With the ideal loop (all timing fields 0)
    every tick measures, steps and acts at once.

    :param params: :class:`fmtej_sim.plant.PlantParams`.
    :param controller: a controller for ``params.arm`` with period ``dt``: anything with
        ``reset()`` and ``compute(q, qd, reference, dt=None)`` returning a
        :class:`fmtej_controller.laws.ControlOutput` (see :mod:`fmtej_controller.registry`).
    :param trajectory: :class:`fmtej_controller.trajectories.TaskTrajectory` of dimension m.
    :param q0: initial joint angles (rad); ``qd0`` rates (rad/s).
    :param dt: control period (s), the tick; ``duration`` simulated time (s).
    :param seed: seed of the measurement noise (and, separately, of the loop's jitter).
    :param progress: called with the simulated seconds run since its last call (every 1000
        ticks), as :func:`fmtej_sim.progress.bar` gives it; None: silent.
    :returns: (columns, info): columns maps names to arrays of N = round(duration / dt)
        samples taken at each tick (the command standing after the tick, the torque the
        actuator delivered at the end of the period, the true state, the controller's
        internals of its last step, ``stepped`` = 1 where the law stepped at this tick);
        info holds the wall time and the law's step count.
    """
    arm = params.arm
    if trajectory.dim != arm.m:
        raise ScenarioError(f'the trajectory has {trajectory.dim} coordinates but the arm '
                            f'controls {arm.m} ({", ".join(arm.task)})')
    steps = int(round(duration / dt))
    n, m, a = arm.n, arm.m, arm.a
    plant = Plant(params, q0, qd0, seed=seed)
    loop = SensorLoop(plant, seed=seed)
    sampled = SampledController(controller, dt)
    sample = trajectory.sample
    deliveries, advance, command = loop.deliveries, loop.advance, loop.command
    observe, due, step = sampled.observe, sampled.due, sampled.step
    out = None
    idle = ControlOutput([0.0] * a, [0.0] * a, {k: [math.nan] * m for k in INTERNAL_NAMES},
                         False, '', [math.nan] * m, [math.nan] * m)
    log_state, log_applied, log_out, log_ref, log_stepped = [], [], [], [], []
    # The loop keeps every step's output alive and creates no reference cycles: the cyclic
    # garbage collector would only rescan the growing log (a quarter of the loop's time).
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        wall = time.perf_counter()
        for k in range(steps):
            # The tick's time through integer nanoseconds (see the stamps below).
            t = at_stamp_resolution(k * dt)
            for s in deliveries():
                # Stamps and the tick's time through integer nanoseconds, as the controller
                # node reads them from messages and its clock: the graph in lockstep then
                # computes from the same floats.
                observe(s.joints, s.q, s.qd, at_stamp_resolution(s.stamp))
            stepped = due()
            if stepped:
                # A refused measurement (MeasurementError) means the simulation broke: it
                # stops the run, where a node would command zero torque and keep going.
                out = step(at_stamp_resolution(plant.t), sample)
                command(out.tau)                     # acts from plant.t + actuation delay
            log_state.append(plant.x)
            log_out.append(out or idle)
            log_ref.append(sample(t)[0])
            log_stepped.append(stepped)
            log_applied.append(advance(dt))
            if progress is not None and k % 1000 == 999:
                progress(1000 * dt)
        if progress is not None:
            progress((steps % 1000) * dt)
        wall = time.perf_counter() - wall
    finally:
        if gc_was_enabled:
            gc.enable()
    log_cmd = [o.tau for o in log_out]
    log_internal = [o.internals for o in log_out]
    degenerate = [o.degenerate for o in log_out]
    status = next((o.status for o in reversed(log_out) if o.status), '')
    cols = {'t': np.array([at_stamp_resolution(k * dt) for k in range(steps)])}
    state = np.asarray(log_state)
    for i in range(n):
        cols[f'q{i + 1}'] = state[:, i]
    for i in range(n):
        cols[f'qd{i + 1}'] = state[:, n + i]
    # The task coordinate from the true state (what a perfect external sensor would see),
    # and the true error against the reference of the same instant.
    true_task = np.asarray([[kinematics_lists(arm, s[:n])[r] for r in arm.task_rows]
                            for s in log_state])
    xd = np.asarray(log_ref)
    sfx = _suffixes(arm.task, m)
    for c, coord in enumerate(arm.task):
        cols[coord] = true_task[:, c]
        cols[f'{coord}_des'] = xd[:, c]
    for c, coord in enumerate(arm.task):
        cols[f'e_true{sfx[c]}'] = xd[:, c] - true_task[:, c]
    sfx_tau = _suffixes([str(j + 1) for j in range(a)], a)
    cmd, applied = np.asarray(log_cmd), np.asarray(log_applied)
    for j, suffix in enumerate(sfx_tau):
        cols[f'tau_cmd{suffix}'] = cmd[:, j]
        cols[f'tau_applied{suffix}'] = applied[:, j]
    for name in INTERNAL_NAMES:
        values = np.asarray([row[name] for row in log_internal], dtype=float)
        for c, suffix in enumerate(sfx):
            cols[f'{name}{suffix}'] = values[:, c]
    cols['degenerate'] = np.asarray(degenerate, dtype=float)
    cols['stepped'] = np.asarray(log_stepped, dtype=float)
    info = {'wall_time_s': wall, 'real_time_factor': duration / wall if wall > 0 else math.inf,
            'last_status': status, 'law_steps': int(sum(log_stepped))}
    return cols, info


def run_metrics(cols: Mapping[str, np.ndarray], arm: PlanarArm, trajectory: TaskTrajectory,
                options: Mapping[str, float],
                torque_limit: float | Sequence[float] | None) -> dict[str, float | None]:
    """
    Return the metrics of :func:`fmtej_controller.metrics.compute_metrics` for task coordinate 0.

    It adds the effective-Jacobian figures that tell whether the null motion lost the task.

    The error is the true one (``e_true``: the reference against the end-effector of the true
    state), not the controller's measured ``e``: through a loop with latency the measured
    error lags the arm and would hide what the arm does. The torque-quality figures are of
    the commanded torque (``tau_cmd``), the energy and saturation of the applied one.
    """
    coord = arm.task[0]
    sfx = '' if arm.m == 1 else f'_{coord}'

    def torque(name):
        if arm.a == 1:
            return cols[name]
        return np.stack([cols[f'{name}_{j + 1}'] for j in range(arm.a)], axis=1)

    metrics = compute_metrics(cols['t'], cols[f'e_true{sfx}'], torque('tau_applied'),
                              y=cols[coord], y_des=cols[f'{coord}_des'],
                              step_initial=trajectory.initial_value()[0],
                              step_final=trajectory.final_value()[0],
                              torque_limit=torque_limit, tau_cmd=torque('tau_cmd'), **options)
    ja = np.abs(cols[f'ja_eff{sfx}'])
    ja = ja[np.isfinite(ja)]           # NaN before the law's first step
    metrics['min_abs_ja_eff_m'] = float(np.min(ja)) if ja.size else None
    metrics['final_abs_ja_eff_m'] = float(ja[-1]) if ja.size else None
    metrics['degenerate_fraction'] = float(np.mean(cols['degenerate']))
    return metrics


def write_timeseries(path: str | Path, cols: Mapping[str, np.ndarray]) -> None:
    """Write columns as CSV with a header row (full float precision)."""
    names = list(cols)
    data = np.column_stack([cols[k] for k in names])
    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        writer.writerows(data.tolist())


def simulate(scenario: Scenario,
             name: str) -> tuple[dict[str, np.ndarray], dict[str, Any], PlantParams, Any]:
    """
    Run controller ``name`` on a :class:`fmtej_sim.scenario.Scenario` (:func:`parse`'s).

    Return (columns, metrics, params, controller).

    The metrics are those of :func:`run_metrics` plus the wall time and real-time factor.

    :raises fmtej_sim.plant.PlantDiverged: naming the controller, when the simulation blew up.
    """
    params, controller = scenario.plant, scenario.controller(name)
    try:
        with progress_bar(scenario.duration, name) as tick:
            cols, info = run_closed_loop(params, controller, scenario.trajectory, scenario.q0,
                                         scenario.qd0, scenario.control_period,
                                         scenario.duration, seed=scenario.seed, progress=tick)
    except PlantDiverged as exc:
        raise PlantDiverged(f'{name}: {exc}') from None
    metrics = run_metrics(cols, params.arm, scenario.trajectory, scenario.metrics,
                          controller.config.torque_limit)
    metrics.update(info)
    return cols, metrics, params, controller


RUN_FILES = ('summary.md', 'error_torque.png')
"""What :func:`run_scenario` writes at the top of its folder, beside one folder per
controller."""

CONTROLLER_FILES = ('timeseries.csv', 'metrics.json', 'plot.png', 'fuzzy_internals.png')
"""What :func:`run_scenario` writes in a controller's folder."""


def prepare_out(out_dir: str | Path) -> Path:
    """
    Return the output folder, emptied of an earlier run's files, before anything is simulated.

    A folder that holds only what an earlier ``fmtej-experiment`` wrote there (its summary
    and its controllers' folders) is cleared, so no controller of the earlier run is left
    beside the new summary; a file, or a folder holding anything else, is a ScenarioError
    (nothing that is not ours is deleted).
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ScenarioError(f'--out {out_dir} is a file, not a folder')
    if not out_dir.exists():
        return out_dir
    entries = sorted(out_dir.iterdir())
    if not entries:
        return out_dir
    ours = (out_dir / 'summary.md').is_file()
    foreign = [e.name for e in entries if not (
        (e.is_file() and e.name in RUN_FILES)
        or (e.is_dir() and e.name in CONTROLLER_NAMES
            and all(f.is_file() and f.name in CONTROLLER_FILES for f in e.iterdir())))]
    if not ours or foreign:
        shown = ', '.join(foreign[:5] or [e.name for e in entries[:5]])
        raise ScenarioError(f'--out {out_dir} holds files that are not an earlier '
                            f'fmtej-experiment run ({shown}); choose an empty or a new folder')
    for entry in entries:
        if entry.is_dir():
            for item in entry.iterdir():
                item.unlink()
            entry.rmdir()
        else:
            entry.unlink()
    return out_dir


def run_scenario(scenario: Scenario, controllers: Iterable[str], out_dir: str | Path,
                 plots: bool = True,
                 log: Callable[[str], object] = print) -> dict[str, dict[str, Any]]:
    """
    Run every controller of a parsed scenario into ``out_dir`` (:func:`prepare_out`).

    Write the files; return the metrics.
    """
    from fmtej_sim import plots as plotting   # matplotlib only when plotting
    out_dir = prepare_out(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs, rows = {}, {}
    for name in controllers:
        cols, metrics, params, controller = simulate(scenario, name)
        rows[name] = metrics
        runs[name] = cols
        folder = out_dir / name
        folder.mkdir(exist_ok=True)
        write_timeseries(folder / 'timeseries.csv', cols)
        record = {'scenario': scenario.name, 'controller': name, 'metrics': metrics,
                  'config': _config_record(controller.config),
                  'initial_q_rad': cols_initial(cols, params.arm.n)}
        (folder / 'metrics.json').write_text(json.dumps(record, indent=2) + '\n')
        title = f'{scenario.name}: {name}'
        if plots:
            plotting.plot_controller(cols, folder, name, title,
                                     torque_window_s=metrics['torque_window_start_s'])
            if np.isfinite(cols['D1']).any():
                plotting.plot_fuzzy_internals(cols, folder / 'fuzzy_internals.png', title)
        log(f"{name:10s} ss error {metrics['steady_state_error_m'] * 1e3:8.3f} mm  "
            f"rms {metrics['rms_error_m'] * 1e3:8.3f} mm  "
            f"overshoot {_fmt(metrics['overshoot_percent'])} %  "
            f"torque std {metrics['torque_std_nm']:.3f} N m, chatter "
            f"{metrics['torque_chatter_nm_per_s']:6.2f} N m/s, at limit "
            f"{100.0 * (metrics['torque_at_limit_fraction'] or 0.0):4.1f} % "
            f"(t > {metrics['torque_window_start_s']:g} s)  "
            f"min|Ja~| {_fmt(metrics['min_abs_ja_eff_m'], '.3f')} m  "
            f"({metrics['real_time_factor']:.1f}x real time)")
    if plots:
        start = min(r['torque_window_start_s'] for r in rows.values())
        plotting.plot_error_and_torque(runs, out_dir / 'error_torque.png',
                                       f'{scenario.name}: all controllers',
                                       torque_limit=min(scenario.plant.torque_limit),
                                       torque_window_s=start)
    summary = [f'# {scenario.name}', '', scenario.description, '',
               f'Plant: `{scenario.plant_label}`, control period '
               f'{scenario.control_period * 1e3:g} ms, {scenario.duration:g} s simulated, '
               f'seed {scenario.seed}.', '', summary_table(rows), '']
    (out_dir / 'summary.md').write_text('\n'.join(summary))
    return rows


def cols_initial(cols: Mapping[str, np.ndarray], n: int) -> list[float]:
    """Return the initial joint angles (rad) of a run's columns."""
    return [float(cols[f'q{i + 1}'][0]) for i in range(n)]


def _fmt(value, spec='6.2f'):
    return '   -  ' if value is None else f'{value:{spec}}'


def _config_record(config):
    out = {}
    for key, value in vars(config).items():
        if hasattr(value, '__dataclass_fields__'):
            value = {k: v for k, v in vars(value).items() if not k.startswith('_')}
        out[key] = value if not isinstance(value, float) or math.isfinite(value) else str(value)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='fmtej-experiment',
        description="Run the paper's controllers on the simulated arm and write time series, "
                    'metrics, plots and a summary.')
    parser.add_argument('--scenario', default='case2',
                        help=f'built-in name {builtin_names()} or a scenario YAML file')
    parser.add_argument('--plant', help="plant preset replacing the scenario's (rig, table5)")
    parser.add_argument('--loop', help="loop timing replacing the plant's: "
                        f'{", ".join(loop_names())} (docs/plant.md)')
    parser.add_argument('--controller', action='append', dest='controllers',
                        help='controller to run, repeatable: '
                        f'{", ".join(CONTROLLER_NAMES)}, or all (the paper\'s six laws and '
                        'fmtej_rig)')
    parser.add_argument('--set', action='append', default=[], dest='overrides',
                        metavar='KEY=VALUE', help='override a scenario field, e.g. '
                        'controller.e_max=3.0 or plant.viscous=[0.0,0.01] (YAML values)')
    parser.add_argument('--duration', type=float, help='simulated time (s)')
    parser.add_argument('--seed', type=int, help='measurement-noise seed')
    parser.add_argument('--out', default='results/experiment', help='output folder')
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    enable_progress()
    try:
        scenario = load_scenario(args.scenario)
        if args.plant:
            if isinstance(scenario['plant'], dict):
                scenario['plant']['preset'] = args.plant
            else:
                scenario['plant'] = args.plant
        if args.loop:
            apply_override(scenario, f'plant.loop={args.loop}')
        for assignment in args.overrides:
            apply_override(scenario, assignment)
        if args.duration is not None:
            scenario['duration'] = args.duration
        if args.seed is not None:
            scenario['seed'] = args.seed
        if args.controllers:
            scenario['controllers'] = args.controllers      # parse expands 'all'
        parsed = parse(scenario)
        print(f'scenario {parsed.name}, plant {parsed.plant_label}, {parsed.duration:g} s -> '
              f'{args.out}')
        # Refuses a bad --out (prepare_out) before it simulates anything.
        run_scenario(parsed, parsed.controllers, args.out, plots=not args.no_plots)
    except ScenarioError as exc:
        print(f'fmtej-experiment: {exc}', file=sys.stderr)
        return 2
    except PlantDiverged as exc:
        print(f'fmtej-experiment: {exc}', file=sys.stderr)
        return 3
    print(f'wrote {Path(args.out) / "summary.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
