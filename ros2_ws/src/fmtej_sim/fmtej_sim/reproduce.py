"""
Regenerate docs/reproduction.md: every claim of the paper as a measured row, with verdicts.

``fmtej-reproduce [--out docs] [--quick]`` runs, on the simulated arm,

1. cases 1 and 2 from the paper's initial state for MTEJ, MTEJ + kI = 100, MTEJ + kI = 250 and
   the fuzzy MTEJ with integrator (Table-4 gains), and fmtej_rig, on the rig-like arm (Coulomb
   friction and deadband) and on the Table-5 arm, each on the ideal loop and through the rig's
   loop, with the metrics table (torque quality included) and figures like Figs. 6-9;
2. how much of the integral command builds up during the transient (Figs. 8-9);
3. section 5: fuzzy MTEJ against the adaptive neural network, both inverse-kinematics branches
   of the start point, with min |Ja~| per run and the per-step compute time;
4. each ambiguous reading both ways (e_max units, L1/L2, tau^ before/after saturation and
   filtering, command low-pass, control period);
5. what breaks: a sweep of kI for the fixed and the fuzzy integrator;

and writes ``OUT/reproduction.md`` and ``OUT/figures/*.png``. Verdicts come from the explicit
rules in :data:`RULES`, applied to the numbers in the tables; nothing is typed in by hand.
"""

import argparse
from collections.abc import Iterable, Mapping, Sequence
import math
from pathlib import Path
import sys
import time
from types import ModuleType
from typing import Any

from fmtej_sim.experiment import simulate
from fmtej_sim.progress import enable as enable_progress
from fmtej_sim.scenario import apply_override, load_scenario, parse, Scenario
import numpy as np

PAPER_LAWS = ('mtej', 'mtej_i100', 'mtej_i250', 'fmtej')

LOOPS = ('ideal', 'rig')
"""Each case runs on the ideal loop (measure, compute, act at each 1 ms tick, as the paper's
simulation) and through the rig's loop (docs/plant.md, 'The loop')."""

RULES = {
    'keeps_error': 'plain MTEJ keeps a steady-state error: its error is >= 1 mm and >= 5x the '
                   "fuzzy controller's",
    'integrator_removes': "a fixed integrator removes it: its error is <= 1/3 of plain MTEJ's",
    'integrator_overshoots': "a fixed integrator overshoots: overshoot >= plain MTEJ's + 5 "
                             'points',
    'fuzzy_removes': "the fuzzy version removes it: its error is <= 1/3 of plain MTEJ's",
    'fuzzy_least_overshoot': 'the fuzzy version has the least overshoot of the integrating '
                             'controllers: >= 2 points below both fixed integrators',
    'fuzzy_fastest': 'the fuzzy version settles first (1 mm band) among the integrating '
                     'controllers',
    'integral_quiet': 'the integral command is almost inactive in the transient: its mean '
                      "magnitude there is below 20 % of the proportional action's",
}


def _scenario(base, *assignments):
    scenario = load_scenario(base)
    for assignment in assignments:
        apply_override(scenario, assignment)
    return parse(scenario)


def _mm(value, digits=3):
    return '-' if value is None or not math.isfinite(value) else f'{value * 1e3:.{digits}f}'


def _num(value, fmt='.2f'):
    return '-' if value is None or not math.isfinite(value) else format(value, fmt)


def _verdict(flag):
    return {True: 'reproduced', False: 'not reproduced', None: 'not measurable'}[flag]


def transient_end(cols: Mapping[str, np.ndarray]) -> float:
    """End of the transient (s): the last time the true |e| is above 10 % of its largest."""
    e = np.abs(cols['e_true'])
    above = np.nonzero(e > 0.1 * np.max(e))[0]
    return float(cols['t'][above[-1]]) if above.size else float(cols['t'][0])


def integral_share(cols: Mapping[str, np.ndarray],
                   kp: float) -> tuple[float, float, float, float, float]:
    """
    How active the integral command is during the transient.

    :returns: (transient end s; kI~ int e there (N); its final value (N, mean over the last
        2 s); their ratio, the fraction of the final value built in the transient (NaN when
        the final value is below 1 mN); and mean |kI~ int e| / mean |kP e| over the
        transient, the integral's share beside the proportional action while the error is
        large).
    """
    t_end = transient_end(cols)
    cmd = np.nan_to_num(cols['integral_cmd'])
    k = min(int(np.searchsorted(cols['t'], t_end)), len(cmd) - 1)
    final = float(np.mean(cmd[cols['t'] >= cols['t'][-1] - 2.0]))
    fraction = cmd[k] / final if abs(final) >= 1e-3 else math.nan
    e = np.nan_to_num(cols['e'])           # NaN before the law's first step
    beside_p = float(np.mean(np.abs(cmd[:k + 1])) / (kp * np.mean(np.abs(e[:k + 1]))))
    return t_end, float(cmd[k]), final, float(fraction), beside_p


class Report:
    """Collects Markdown sections and the figures they refer to."""

    def __init__(self, out, log):
        self.out = Path(out)
        self.figures = self.out / 'figures'
        self.figures.mkdir(parents=True, exist_ok=True)
        self.lines = []
        self.log = log
        self.runs = 0

    def add(self, *lines: str) -> None:
        self.lines.extend(lines)

    def run(self, scenario: Scenario,
            name: str) -> tuple[dict[str, np.ndarray], dict[str, Any], Any]:
        start = time.perf_counter()
        cols, metrics, params, controller = simulate(scenario, name)
        self.runs += 1
        self.log(f'  {scenario.name:>10s} {name:10s} ss {_mm(metrics["steady_state_error_m"])}'
                 f' mm ({time.perf_counter() - start:.1f} s)')
        return cols, metrics, controller


def case_section(report: Report, plot: ModuleType, case: str, plant: str, duration: float,
                 loop: str) -> tuple[dict[str, dict[str, bool | None]], dict[str, dict[str, Any]]]:
    """
    Cases 1/2 on one plant through one loop: table, figures, claim verdicts.

    The paper's four laws and fmtej_rig; returns ({'fmtej': verdicts, 'fmtej_rig': verdicts},
    rows), the verdicts of the paper's claims with each fuzzy controller in the fuzzy role.
    """
    scenario = _scenario(case, f'plant={plant}', f'plant.loop={loop}', f'duration={duration}')
    runs, rows = {}, {}
    for name in PAPER_LAWS + ('fmtej_rig',):
        cols, metrics, controller = report.run(scenario, name)
        runs[name], rows[name] = cols, metrics
    tag = f'{case}_{plant}_{loop}'
    where = f'{case} on the {plant} arm, {loop} loop'
    start = min(m['torque_window_start_s'] for m in rows.values())
    plot.plot_error_and_torque(runs, report.figures / f'{tag}_error_torque.png', where,
                               torque_limit=controller.config.torque_limit,
                               torque_window_s=start)
    for name, label in (('fmtej', 'fuzzy'), ('fmtej_rig', 'fuzzy_rig'), ('mtej_i250', 'i250')):
        plot.plot_fuzzy_internals(runs[name], report.figures / f'{tag}_{label}_internals.png',
                                  f'{where}: {name} internals')
    point = case != 'case1'
    report.add(f'### {case} on the `{plant}` arm, `{loop}` loop ({duration:g} s)', '',
               '| controller | ss error (mm) | RMS (mm) | overshoot (%) | settling 2 % (s) | '
               'settling 1 mm (s) | torque std t>10 s (N m) | chatter (N m/s) | '
               'at limit t>10 s (%) | energy (N^2 m^2 s) | min \\|Ja~\\| (m) |',
               '|---|---|---|---|---|---|---|---|---|---|---|')
    for name, m in rows.items():
        report.add(f'| {name} | {_mm(m["steady_state_error_m"])} | {_mm(m["rms_error_m"], 2)} '
                   f'| {_num(m["overshoot_percent"], ".1f")} | {_num(m["settling_time_s"])} '
                   f'| {_num(m["settling_time_abs_s"])} '
                   f'| {_num(m["torque_std_nm"], ".3f")} '
                   f'| {_num(m["torque_chatter_nm_per_s"], ".2f")} '
                   f'| {_num(100.0 * m["torque_at_limit_fraction"], ".1f")} '
                   f'| {_num(m["control_energy_n2m2s"], ".3f")} '
                   f'| {_num(m["min_abs_ja_eff_m"], ".3f")} |')
    report.add('', f'![{tag}](figures/{tag}_error_torque.png)', '',
               f'Internals (Figs. 8-9): [fmtej](figures/{tag}_fuzzy_internals.png), '
               f'[fmtej_rig](figures/{tag}_fuzzy_rig_internals.png), '
               f'[mtej_i250](figures/{tag}_i250_internals.png).', '')
    kp = controller.config.kp
    verdicts = {fuzzy: claim_verdicts(rows, runs, fuzzy, kp, point)
                for fuzzy in ('fmtej', 'fmtej_rig')}
    shares = {n: integral_share(runs[n], kp)
              for n in ('mtej_i100', 'mtej_i250', 'fmtej', 'fmtej_rig')}
    report.add('The integral command during the transient (until the last time |e| is above '
               '10 % of its peak): its value then against its final value (mean of the last '
               '2 s), and its mean magnitude beside the proportional action kP e over the '
               'transient:', '',
               '| controller | transient ends (s) | kI~ int e then (N) | final (N) | '
               'fraction of the final value | mean \\|kI~ int e\\| / mean \\|kP e\\| |',
               '|---|---|---|---|---|---|')
    for name, (t_end, at, final, fraction, beside_p) in shares.items():
        report.add(f'| {name} | {t_end:.2f} | {at:.3f} | {final:.3f} | {_num(fraction)} | '
                   f'{beside_p:.2f} |')
    report.add('', '| claim (rule) | fmtej | fmtej_rig in its place |', '|---|---|---|')
    for key in RULES:
        report.add(f'| {RULES[key]} | **{_verdict(verdicts["fmtej"][key])}** | '
                   f'{_verdict(verdicts["fmtej_rig"][key])} |')
    report.add('')
    return verdicts, rows


def claim_verdicts(rows: Mapping[str, Mapping[str, Any]],
                   runs: Mapping[str, Mapping[str, np.ndarray]], fuzzy: str, kp: float,
                   point: bool) -> dict[str, bool | None]:
    """Judge the paper's claims on one run set, with controller ``fuzzy`` as the fuzzy MTEJ."""
    ss = {n: rows[n]['steady_state_error_m'] for n in rows}
    over = {n: rows[n]['overshoot_percent'] for n in rows}
    settle = {n: rows[n]['settling_time_abs_s'] for n in rows}
    fixed = ('mtej_i100', 'mtej_i250')
    return {
        'keeps_error': ss['mtej'] >= 1e-3 and ss['mtej'] >= 5 * ss[fuzzy],
        'integrator_removes': all(ss[n] <= ss['mtej'] / 3 for n in fixed),
        'integrator_overshoots': (all(over[n] >= over['mtej'] + 5 for n in fixed)
                                  if point else None),
        'fuzzy_removes': ss[fuzzy] <= ss['mtej'] / 3,
        'fuzzy_least_overshoot': (all(over[fuzzy] <= over[n] - 2 for n in fixed)
                                  if point else None),
        'fuzzy_fastest': (settle[fuzzy] is not None
                          and all(settle[n] is None or settle[fuzzy] < settle[n]
                                  for n in fixed)),
        'integral_quiet': integral_share(runs[fuzzy], kp)[4] < 0.2,
    }


def section5(report: Report,
             plot: ModuleType) -> dict[tuple[int, str], tuple[dict[str, Any], float]]:
    """Fuzzy MTEJ against the neural network on the Table-5 tracking scenario."""
    report.add('## Section 5: fuzzy MTEJ against the adaptive neural network', '',
               'Table-5 arm, y_d = 0.2 sin 0.5t, start at rest at (0.55, 0.1) m, 0.1 N m Coulomb '
               'friction, +-0.5 N m, 20 s. Both inverse-kinematics branches of the start point. '
               'RMS after 5 s; compute time = wall time of the closed loop per control step '
               '(plant included, the same plant for both).', '',
               '| branch | controller | RMS after 5 s (mm) | ss error (mm) | min \\|Ja~\\| (m) | '
               'us per step |', '|---|---|---|---|---|---|')
    out, figures = {}, []
    for branch in (1, -1):
        scenario = _scenario('section5', f'initial_state.branch={branch}',
                             'metrics.transient_s=5.0')
        runs = {}
        for name in ('fmtej', 'ann'):
            cols, metrics, controller = report.run(scenario, name)
            runs[name] = cols
            us = metrics['wall_time_s'] / len(cols['t']) * 1e6
            out[branch, name] = (metrics, us)
            report.add(f'| {branch:+d} | {name} | {_mm(metrics["rms_error_m"], 2)} | '
                       f'{_mm(metrics["steady_state_error_m"])} | '
                       f'{_num(metrics["min_abs_ja_eff_m"], ".3f")} | {us:.0f} |')
        name = f'section5_branch{branch:+d}.png'.replace('+', 'p').replace('-', 'm')
        plot.plot_error_and_torque(runs, report.figures / name,
                                   f'section 5, branch {branch:+d}: fuzzy MTEJ and ANN',
                                   torque_limit=controller.config.torque_limit)
        figures.append(name)
    report.add('', *(f'![section 5](figures/{name})' for name in figures))
    lost = [f'{name} (branch {b:+d})' for (b, name), (m, _) in out.items()
            if m['min_abs_ja_eff_m'] < 0.01]
    cheaper = all(out[b, 'fmtej'][1] < out[b, 'ann'][1] for b in (1, -1))
    better = [b for b in (1, -1)
              if out[b, 'fmtej'][0]['rms_error_m'] < out[b, 'ann'][0]['rms_error_m']]
    report.add('', f'- Runs that reached Ja~ = 0 (min |Ja~| < 0.01 m): '
               f'{", ".join(lost) if lost else "none"}.',
               f'- FMTEJ has the lower RMS error on branch(es): '
               f'{", ".join(f"{b:+d}" for b in better) if better else "none"}.',
               f'- FMTEJ cheaper per step than the ANN on both branches: '
               f'**{"reproduced" if cheaper else "not reproduced"}**.', '')
    return out


AMBIGUITIES = (
    ("e_max, e'_max", (('3 mm, 30 mm/s (default)', ()),
                       ('3 m, 30 m/s (literal)', ('controller.e_max=3.0',
                                                  'controller.de_max=30.0')))),
    ('L1/L2 reading', (('b (default)', ()), ('a', ('controller.l_reading=a',)))),
    ('tau^_{t-dt}', (('raw, before saturation and filter (default)', ()),
                     ('applied, after them', ('controller.memory_source=applied',)))),
    ('command low-pass', (('100 Hz (default)', ()), ('none', ('controller.filter_cutoff_hz=0',)),
                          ('20 Hz', ('controller.filter_cutoff_hz=20',)),
                          ('200 Hz', ('controller.filter_cutoff_hz=200',)))),
    ('control period', (('1 ms (default)', ()), ('2 ms', ('control_period=0.002',
                                                          'controller.filter_cutoff_hz=100')),
                        ('5 ms', ('control_period=0.005', 'controller.filter_cutoff_hz=50')))),
)


def ambiguity_section(report: Report, plant: str, duration: float) -> None:
    report.add(f'## The open readings, both ways (case 2, `{plant}` arm, {duration:g} s)', '',
               "Each cell: steady-state error (mm) / overshoot (%). The paper's reported "
               'behaviour is: plain MTEJ keeps an error, the fixed integrators remove it with '
               'overshoot, the fuzzy version removes it with the least overshoot. "paper '
               'pattern" counts how many of those four statements a reading gives (rules '
               'above).', '')
    for title, readings in AMBIGUITIES:
        report.add(f'### {title}', '',
                   '| reading | ' + ' | '.join(PAPER_LAWS) + ' | paper pattern |',
                   '|---|' + '---|' * (len(PAPER_LAWS) + 1))
        for label, assignments in readings:
            scenario = _scenario('case2', f'plant={plant}', f'duration={duration}',
                                 *assignments)
            rows = {name: report.run(scenario, name)[1] for name in PAPER_LAWS}
            ss = {n: rows[n]['steady_state_error_m'] for n in rows}
            over = {n: rows[n]['overshoot_percent'] for n in rows}
            fixed = ('mtej_i100', 'mtej_i250')
            pattern = [ss['mtej'] >= 1e-3 and ss['mtej'] >= 5 * ss['fmtej'],
                       all(ss[n] <= ss['mtej'] / 3 and over[n] >= over['mtej'] + 5
                           for n in fixed),
                       ss['fmtej'] <= ss['mtej'] / 3,
                       all(over['fmtej'] <= over[n] - 2 for n in fixed)]
            report.add(f'| {label} | ' + ' | '.join(
                f'{_mm(ss[n])} / {_num(over[n], ".1f")}' for n in PAPER_LAWS)
                + f' | {sum(pattern)} of 4 |')
        report.add('')


def ki_sweep(report: Report, plant: str, duration: float,
             gains: Iterable[float]) -> dict[tuple[str, float], str]:
    report.add(f'## What breaks: the integral gain (case 2, `{plant}` arm, {duration:g} s)', '',
               'The fixed integrator (MTEJ + kI) and the fuzzy one (kI~ = (0.5 + D1) kI) at the '
               'same kI. State at the end of the run: *converged* (|e| < 2 mm over the last '
               '2 s), *limit cycle* (the command saturated more than 5 % of the last 10 s or '
               'the error swings over 10 mm there), *lost* (|Ja~| < 0.01 m or |e| > 0.1 m '
               'at the end), otherwise *hunting*; and the smallest |Ja~| on the way.', '',
               '| kI | fixed: ss (mm) / overshoot (%) / min \\|Ja~\\| (m) / state '
               '| fuzzy: ss (mm) / overshoot (%) / min \\|Ja~\\| (m) / state |',
               '|---|---|---|')
    states = {}
    for ki in gains:
        cells = []
        for name in ('mtej_i250', 'fmtej'):
            scenario = _scenario('case2', f'plant={plant}', f'duration={duration}',
                                 f'controller_overrides={{{name}: {{ki: {ki}}}}}')
            cols, m, controller = report.run(scenario, name)
            state = classify(cols, m, controller.config.torque_limit)
            states[name, ki] = state
            cells.append(f'{_mm(m["steady_state_error_m"])} / '
                         f'{_num(m["overshoot_percent"], ".1f")} / '
                         f'{m["min_abs_ja_eff_m"]:.3f} / {state}')
        report.add(f'| {ki:g} | ' + ' | '.join(cells) + ' |')
    report.add('')
    return states


def classify(cols: Mapping[str, np.ndarray], metrics: Mapping[str, Any],
             torque_limit: float) -> str:
    """converged, limit cycle, lost or hunting (see the sweep's description)."""
    t, e = cols['t'], cols['e']
    last10 = t >= t[-1] - 10.0
    sat = np.abs(cols['tau_cmd'][last10]) >= 0.999 * torque_limit
    swing = float(np.max(e[last10]) - np.min(e[last10]))
    if metrics['final_abs_ja_eff_m'] < 0.01 or abs(e[-1]) > 0.1:
        return 'lost'
    if np.mean(sat) > 0.05 or swing > 0.01:
        return 'limit cycle'
    if metrics['steady_state_error_m'] < 2e-3:
        return 'converged'
    return 'hunting'


def main(argv: Sequence[str] | None = None) -> int:
    enable_progress()
    parser = argparse.ArgumentParser(prog='fmtej-reproduce',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--out', default='docs', help='folder of reproduction.md and figures/')
    parser.add_argument('--quick', action='store_true',
                        help='shorter runs and fewer sweeps (a smoke test, not the report)')
    args = parser.parse_args(argv)
    from fmtej_sim import plots   # matplotlib only here
    report = Report(args.out, log=lambda text: print(text, flush=True))
    start = time.perf_counter()
    long = 10.0 if args.quick else 30.0
    report.add("# Reproduction of the paper's claims", '',
               'Generated by `fmtej-reproduce` (run it with `bash scripts/reproduce.sh`); do not '
               'edit by hand. Every number comes from the simulated arm of docs/plant.md with the '
               'defaults of docs/control-laws.md unless a row says otherwise. Steady-state '
               'error = mean |e| over the last 2 s; overshoot in % of the point-to-point step; '
               'settling times from the start of the run.', '')
    report.add("## Cases 1 and 2 from the paper's initial state", '',
               'q = (-0.68, 1.57) rad at rest; Table-4 gains (kP 40, kD 70; kI 100, 250, 350).'
               ' The rig-like arm has Coulomb friction with stiction (0.05/0.06 N m at the '
               'joint), '
               'a 0.01 N m deadband and sensor noise; the Table-5 arm 0.1 N m of Coulomb '
               'friction and ideal sensors.', '')
    summary = {}
    for plant in ('rig', 'table5'):
        for case, duration in (('case2', long), ('case1', 20.0 if not args.quick else 10.0)):
            for loop in LOOPS:
                summary[case, plant, loop], _ = case_section(report, plots, case, plant,
                                                             duration, loop)
    section5(report, plots)
    ambiguity_section(report, 'table5', long)
    gains = (100, 250, 500, 1000, 2000, 4000) if not args.quick else (250, 2000)
    ki_sweep(report, 'table5', long, gains)
    pairs = sorted({(c, p) for c, p, _ in summary}, key=lambda k: (k[1] != 'rig', k[0]))
    report.add('## Verdicts', '',
               "Each cell: on the ideal loop / through the rig's loop / through the rig's loop "
               'with fmtej_rig as the fuzzy controller (- where a claim has no meaning for a '
               'tracking case).', '',
               '| claim | ' + ' | '.join(f'{c} {p}' for c, p in pairs) + ' |',
               '|---|' + '---|' * len(pairs))
    for key, rule in RULES.items():
        cells = []
        for c, p in pairs:
            ideal, rig = summary[c, p, 'ideal'], summary[c, p, 'rig']
            cells.append(' / '.join({True: 'yes', False: 'no', None: '-'}[v[key]] for v in (
                ideal['fmtej'], rig['fmtej'], rig['fmtej_rig'])))
        report.add(f'| {rule} | ' + ' | '.join(cells) + ' |')
    report.add('', f'{report.runs} closed-loop runs, {time.perf_counter() - start:.0f} s of wall '
               'time on the machine that generated this page.', '')
    path = Path(args.out) / 'reproduction.md'
    path.write_text('\n'.join(report.lines))
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
