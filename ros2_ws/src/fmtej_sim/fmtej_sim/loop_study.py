"""
``fmtej-study-loop``: how much of the rig's loop each law tolerates.

It also shows why fmtej_rig is configured as it is (issue #12). Writes ``OUT/delay-margins.md`` and
``OUT/figures/``.

1. **Delay margins.** Case 2 on both arms, from two starting loops (``ideal``: every sensor
   read and every command applied at each 1 ms tick; ``rig``: the rig preset's loop,
   :data:`fmtej_sim.presets.LOOP_PRESETS`), one loop field at a time swept over
   :data:`SWEEPS` with the others at the starting loop's values, for the paper's MTEJ laws and
   ``fmtej_rig``. A law *holds* at a setting when (:func:`holds`) its commanded torque's
   standard deviation after 10 s is at most :data:`STD_LIMIT_NM` or twice its own on the
   starting loop, whichever is looser (so a law that is already noisy on the starting loop is
   judged by how much the loop adds), it spends at most
   :data:`LIMIT_TIME_S` at the torque limit after the 1 s transient, it keeps the task
   (min |Ja~| above 0.05 m), and its steady-state error is at most twice its own on the
   starting loop or 0.3 mm above it, whichever is looser. The margin is the last value of the
   sweep (from the best setting towards the worst) up to which it holds at every value.
2. **Ablation**: fmtej_rig with each of its options put back to the paper's literal reading,
   over several seeds, on the rig loop, the 30 fps / 50 ms loop, and the rig loop with the
   shoulder read at every 1 ms tick (a faster drive: the law steps at 1 kHz).
3. **fmtej_rig against the issue's bounds**, over the same seeds: case 2 on the rig, ideal and
   slow loops, case 1 on the rig and ideal loops.

Every number in the page is printed by this command; runs go to a process pool (``--jobs``).
"""

import argparse
from collections.abc import Callable, Iterable, Mapping, Sequence
import csv
import os
from pathlib import Path
import sys
import time
from typing import Any

from fmtej_sim.presets import LOOP_PRESETS
from fmtej_sim.progress import enable as enable_progress
from fmtej_sim.runs import execute
from fmtej_sim.scenario import apply_override, load_scenario, parse, Scenario
import numpy as np

LAWS = ('mtej', 'mtej_i100', 'mtej_i250', 'fmtej', 'fmtej_rig')

RunKey = tuple[str | float, ...]     # a run's key in the results (see main)

SWEEPS = {
    # field: values from the best setting to the worst (0: every 1 ms tick, no delay)
    'elbow_latency_s': (0.0, 0.002, 0.005, 0.01, 0.02, 0.035, 0.05, 0.075, 0.1, 0.15),
    'elbow_rate_hz': (0.0, 240.0, 120.0, 60.0, 30.0, 15.0, 7.5),
    'shoulder_latency_s': (0.0, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02),
    'shoulder_rate_hz': (0.0, 500.0, 200.0, 100.0, 50.0),
}

STD_LIMIT_NM = 0.05     # torque std after 10 s above this: the command chatters (N m)
LIMIT_TIME_S = 0.05     # time at the torque limit after the transient above this (s)
MIN_JA_M = 0.05         # min |Ja~| below this: the null motion lost the task (m)

ABLATION = (
    ('fmtej_rig', ()),
    ('no observer', ('controller.observer=null',)),
    ('rate_discretisation none', ('controller.rate_discretisation=none',)),
    ('integral_form gain_times_integral', ('controller.integral_form=gain_times_integral',)),
    ('memory_time_s 0 (per step)', ('controller.memory_time_s=0',)),
    ('memory_gain_limit 1', ('controller.memory_gain_limit=1.0',)),
    ('no rest band', ('controller.rest_error_m=0',)),
    ('rest_leak_s 0 (hold)', ('controller.rest_leak_s=0',)),
)

ABLATION_LOOPS = (
    ('rig', 'rig', ()), ('rig_slow', 'rig_slow', ()),
    ('rig, shoulder at every 1 ms tick', 'rig', ('plant.shoulder_rate_hz=0',)),
)
"""(label, loop preset, extra assignments) of the ablation's loops."""

BOUNDS = (
    ('case2', 'rig', 'rig'), ('case2', 'rig', 'ideal'), ('case2', 'rig', 'rig_slow'),
    ('case1', 'rig', 'rig'), ('case1', 'rig', 'ideal'),
    ('case2', 'table5', 'rig'), ('case2', 'table5', 'ideal'),
)


def scenario_for(case: str, plant: str, loop: str, assignments: Iterable[str] = (),
                 duration: float | None = None, seed: int = 0) -> Scenario:
    """
    Return the parsed scenario (:func:`fmtej_sim.scenario.parse`) for ``case``.

    It is ``case`` on ``plant`` through ``loop`` (a loop preset name), then the ``assignments``
    (``--set`` style).
    """
    scenario = load_scenario(case)
    apply_override(scenario, f'plant={plant}')
    apply_override(scenario, f'plant.loop={loop}')
    for assignment in assignments:
        apply_override(scenario, assignment)
    if duration is not None:
        scenario['duration'] = duration
    scenario['seed'] = seed
    return parse(scenario)


def run_all(tasks: Sequence[tuple[RunKey, str, Scenario]], jobs: int,
            log: Callable[[str], object]) -> dict[RunKey, dict[str, Any]]:
    """
    Run (key, controller, scenario) tasks in a pool (:func:`fmtej_sim.runs.execute`).

    Return {key: metrics}; a log line every 25 runs.
    """
    start = time.perf_counter()
    finished = [0]

    def done(n):
        before, finished[0] = finished[0], finished[0] + n
        if finished[0] // 25 > before // 25 or finished[0] == len(tasks):
            log(f'  {finished[0]}/{len(tasks)} runs ({time.perf_counter() - start:.0f} s)')
    return execute(tasks, jobs, chunk=2, done=done)


def holds(metrics: Mapping[str, Any], base: Mapping[str, Any]) -> bool:
    """
    Return True when a run's torque is quiet, its task kept and its error not grown.

    See the module doc.
    """
    ss, ss0 = metrics['steady_state_error_m'], base['steady_state_error_m']
    limit_time = metrics['time_at_limit_after_transient_s'] or 0.0
    quiet = max(STD_LIMIT_NM, 2.0 * base['torque_std_nm'])
    return (metrics['torque_std_nm'] <= quiet and limit_time <= LIMIT_TIME_S
            and (metrics['min_abs_ja_eff_m'] or 0.0) > MIN_JA_M
            and ss <= max(2.0 * ss0, ss0 + 0.3e-3))


def margin(values: Iterable[float], passed: Iterable[bool]) -> float | None:
    """Return the last value up to which every value of the sweep passed, or None."""
    last = None
    for value, ok in zip(values, passed):
        if not ok:
            break
        last = value
    return last


def _fmt_value(field, value):
    if value is None:
        return 'none'
    if field.endswith('_hz'):
        return 'every tick' if value == 0 else f'{value:g} Hz'
    return f'{value * 1e3:g} ms'


def margin_section(lines: list[str], results: Mapping[RunKey, Mapping[str, Any]],
                   arms: Iterable[str], bases: Iterable[str],
                   sweeps: Mapping[str, Sequence[float]], figures: Path, plot: bool) -> None:
    """Write the margins tables (one per arm and starting loop) and their figures."""
    for arm in arms:
        for base in bases:
            lines += [f'### Case 2 on the `{arm}` arm, starting from the `{base}` loop', '',
                      'Margin = the worst setting up to which the law holds at every value of '
                      'the sweep (best to worst); in brackets: what broke at the next value.',
                      '', '| law | ' + ' | '.join(sweeps) + ' |',
                      '|---|' + '---|' * len(sweeps)]
            for law in LAWS:
                cells = []
                for field, values in sweeps.items():
                    start = LOOP_PRESETS[base][field]
                    ref = results[arm, base, law, field, start] if start in values else None
                    ref = ref or results[arm, base, law, field, values[0]]
                    runs = [results[arm, base, law, field, v] for v in values]
                    passed = [holds(m, ref) for m in runs]
                    last = margin(values, passed)
                    cell = _fmt_value(field, last)
                    if last is None or last != values[-1]:
                        k = 0 if last is None else values.index(last) + 1
                        m = runs[k]
                        cell += (f' (at {_fmt_value(field, values[k])}: std '
                                 f'{m["torque_std_nm"]:.3f} N m, '
                                 f'{m["time_at_limit_after_transient_s"] or 0.0:.2f} s at the '
                                 f'limit, ss {m["steady_state_error_m"] * 1e3:.2f} mm)')
                    cells.append(cell)
                lines.append(f'| {law} | ' + ' | '.join(cells) + ' |')
            lines.append('')
            if plot:
                name = f'margins_{arm}_{base}.png'
                plot_sweeps(results, arm, base, sweeps, figures / name)
                lines += [f'![margins {arm} {base}](figures/{name})', '']


def plot_sweeps(results: Mapping[RunKey, Mapping[str, Any]], arm: str, base: str,
                sweeps: Mapping[str, Sequence[float]], path: str | Path) -> None:
    """Torque std and steady-state error against each swept field, one line per law."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(sweeps), figsize=(4.2 * len(sweeps), 6.5), squeeze=False)
    for c, (field, values) in enumerate(sweeps.items()):
        x = np.arange(len(values))
        for law in LAWS:
            runs = [results[arm, base, law, field, v] for v in values]
            axes[0][c].plot(x, [m['torque_std_nm'] for m in runs], marker='.', label=law)
            axes[1][c].plot(x, [m['steady_state_error_m'] * 1e3 for m in runs], marker='.',
                            label=law)
        for r in (0, 1):
            axes[r][c].set_xticks(x, [_fmt_value(field, v).replace('every tick', '1 kHz')
                                      for v in values], rotation=45, fontsize=7)
        axes[0][c].axhline(STD_LIMIT_NM, color='0.3', linestyle=':', linewidth=1.0)
        axes[0][c].set_title(field, fontsize=9)
        axes[0][c].set_ylabel('torque std after 10 s (N m)' if c == 0 else '')
        axes[1][c].set_ylabel('ss error (mm)' if c == 0 else '')
        axes[1][c].set_yscale('log')
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f'case 2, {arm} arm, one field of the {base} loop at a time', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _stats(values, scale=1.0, digits=3):
    arr = np.asarray([np.nan if v is None else v for v in values], dtype=float) * scale
    return f'{np.nanmean(arr):.{digits}f} / {np.nanmax(arr):.{digits}f}'


def seeds_table(lines: list[str], results: Mapping[RunKey, Mapping[str, Any]],
                rows: Iterable[tuple[str, RunKey]], seeds: Iterable[int]) -> None:
    """Write a mean / max over seeds table of the figures the issue bounds."""
    lines += ['| run | ss error (mm) | RMS (mm) | overshoot (%) | torque std t>10 s (N m) | '
              'chatter (N m/s) | at limit after 1 s (s) | energy (N^2 m^2 s) |',
              '|---|---|---|---|---|---|---|---|']
    for label, key in rows:
        ms = [results[key + (s,)] for s in seeds]
        over = [m['overshoot_percent'] for m in ms]
        lines.append(
            f'| {label} | {_stats([m["steady_state_error_m"] for m in ms], 1e3)} '
            f'| {_stats([m["rms_error_m"] for m in ms], 1e3, 2)} '
            f'| {"-" if over[0] is None else _stats(over, 1.0, 1)} '
            f'| {_stats([m["torque_std_nm"] for m in ms])} '
            f'| {_stats([m["torque_chatter_nm_per_s"] for m in ms], 1.0, 2)} '
            f'| {_stats([m["time_at_limit_after_transient_s"] for m in ms], 1.0, 2)} '
            f'| {_stats([m["control_energy_n2m2s"] for m in ms])} |')
    lines.append('')


def write_csv(path: str | Path, results: Mapping[RunKey, Mapping[str, Any]]) -> None:
    keys = sorted({k for m in results.values() for k in m})
    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(['run'] + keys)
        for run, m in sorted(results.items(), key=lambda item: repr(item[0])):
            writer.writerow([' '.join(map(str, run))] + [m.get(k) for k in keys])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='fmtej-study-loop',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--out', default='results/studies/loop',
                        help='folder of delay-margins.md, figures/ and runs.csv')
    parser.add_argument('--duration', type=float, default=20.0,
                        help='simulated time of each margin run (s; >= 12: the torque window '
                        'starts at 10 s)')
    parser.add_argument('--seeds', type=int, default=8,
                        help='seeds of the ablation and the bounds tables')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1, help='worker processes')
    parser.add_argument('--quick', action='store_true',
                        help='one arm, one starting loop, the ends of each sweep, two seeds '
                        '(a smoke test, not the study)')
    parser.add_argument('--no-plots', action='store_true')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.duration < 12.0:
        print('fmtej-study-loop: --duration must be >= 12 s (the torque window starts at 10 s)',
              file=sys.stderr)
        return 2
    if args.seeds < 1 or args.jobs < 1:
        print('fmtej-study-loop: --seeds and --jobs must be >= 1', file=sys.stderr)
        return 2
    # One process: a bar per run. With --jobs the workers' bars would draw over each other.
    enable_progress(args.jobs == 1)
    log = lambda text: print(text, flush=True)   # noqa: E731
    out = Path(args.out)
    figures = out / 'figures'
    figures.mkdir(parents=True, exist_ok=True)
    arms, bases = (('rig',), ('rig',)) if args.quick else (('rig', 'table5'), ('ideal', 'rig'))
    sweeps = ({f: (v[0], v[-1]) for f, v in SWEEPS.items()} if args.quick else SWEEPS)
    seeds = tuple(range(2 if args.quick else args.seeds))
    start = time.perf_counter()
    tasks: list[tuple[RunKey, str, Scenario]] = []
    for arm in arms:
        for base in bases:
            for law in LAWS:
                for field, values in sweeps.items():
                    for value in values:
                        tasks.append(((arm, base, law, field, value), law, scenario_for(
                            'case2', arm, base, (f'plant.{field}={value}',), args.duration)))
    for label, changes in ABLATION:
        for loop_label, loop, extra in ABLATION_LOOPS:
            for seed in seeds:
                tasks.append((('ablation', label, loop_label, seed), 'fmtej_rig',
                              scenario_for('case2', 'rig', loop, extra + changes, seed=seed)))
    for case, arm, loop in BOUNDS:
        for law in ('fmtej', 'fmtej_rig'):
            for seed in seeds:
                tasks.append((('bounds', case, arm, loop, law, seed), law,
                              scenario_for(case, arm, loop, seed=seed)))
    log(f'fmtej-study-loop: {len(tasks)} runs on {args.jobs} process(es)')
    results = run_all(tasks, args.jobs, log)
    write_csv(out / 'runs.csv', results)

    lines = page_header(args)
    margin_section(lines, results, arms, bases, sweeps, figures, not args.no_plots)
    lines += ['## Ablation: fmtej_rig without each of its options', '',
              f'Case 2 on the rig arm, mean / max over seeds {seeds[0]}-{seeds[-1]}.', '']
    for loop_label, _, _ in ABLATION_LOOPS:
        lines += [f'Through the {loop_label} loop:', '']
        seeds_table(lines, results, [(label, ('ablation', label, loop_label))
                                     for label, _ in ABLATION], seeds)
    lines += ["## fmtej_rig and the literal fuzzy MTEJ against the issue's bounds", '',
              f'Mean / max over seeds {seeds[0]}-{seeds[-1]}.', '']
    seeds_table(lines, results, [(f'{case}, {arm} arm, {loop} loop: {law}',
                                  ('bounds', case, arm, loop, law))
                                 for case, arm, loop in BOUNDS
                                 for law in ('fmtej', 'fmtej_rig')], seeds)
    lines += [f'{len(tasks)} closed-loop runs in {time.perf_counter() - start:.0f} s of wall '
              f'time on {args.jobs} process(es).', '']
    path = out / 'delay-margins.md'
    path.write_text('\n'.join(lines))
    log(f'wrote {path}')
    return 0


def page_header(args: argparse.Namespace) -> list[str]:
    return ["# Delay margins of the laws through the rig's loop", '',
            'Generated by `fmtej-study-loop` (`bash scripts/studies.sh loop`'
            + (', `--quick`' if args.quick else '') + '); do not edit by hand. '
            "docs/plant.md defines the loop and argues the `rig` preset's values; "
            'docs/control-laws.md explains fmtej_rig.', '',
            f"A law holds at a setting when its commanded torque's std after 10 s is at most "
            f'{STD_LIMIT_NM:g} N m or twice its own on the starting loop, whichever is looser, '
            'it spends at most {LIMIT_TIME_S:g} s at the +-0.5 N m limit '
            f'after the 1 s transient, min |Ja~| stays above {MIN_JA_M:g} m, and its '
            'steady-state error is at most twice its own on the starting loop (or 0.3 mm '
            f'above it). Margin runs: {args.duration:g} s, seed 0.', '',
            '## Margins', '']


if __name__ == '__main__':
    sys.exit(main())
