"""
``fmtej-tune``: the fuzzy MTEJ's gains and breakpoints tuned by CMA-ES (issue #16, item 5).

The paper gives its gains (Table 4), the thresholds of its soft switch (e_max, e'_max of eq.
10) and the breakpoints of its fuzzy sets (L, L1, L2 of Tables 2-3) without a method to choose
them. This command searches the ``--fields`` of ``--controller`` (default ``fmtej_rig``; by
default :data:`TUNED`: ``kp``, ``kd``, ``ki``, ``e_max``, ``de_max`` and the five membership
breakpoints ``fuzzy.L``, ``fuzzy.L1_rate``, ...; any field the controller node takes as a
parameter) with CMA-ES (the ``cmaes`` package) in log space around the controller's own values
(a factor of ``e^1.5`` either way at most), against a training set of plant variations: a
Latin hypercube over ``--vary`` fields (as fmtej-sweep takes them, seed ``--seed``). The cost
of a candidate is the mean over the training runs of ``log10(steady-state error / 1 mm)``
plus ``10 x`` how far the torque std
after the transient exceeds the spec, relative to it (a chattering command is no solution
however small its error) and 10 for a run that lost the task at Ja~ = 0 or diverged, or for a
candidate the law refuses (an inner breakpoint beyond its outer one).

The result is judged on held-out variations the search never saw (the same hypercube with
seed + 1000): the robustness score (fmtej-sweep's: the fraction within the spec) and the
median error and torque std of the tuned against the starting (paper) values, both printed
and written to ``OUT/tune.md``; ``OUT/tuned.yaml`` is a parameter file of the controller node
(``--params-file``) with the tuned values.
"""

import argparse
from collections.abc import Callable, Mapping, Sequence
import copy
import math
import os
from pathlib import Path
import sys
import time
from typing import Any

from fmtej_controller.parameters import nested_fields, parameter_specs
from fmtej_controller.registry import controller_config
from fmtej_sim.progress import enable as enable_progress
from fmtej_sim.runs import execute
from fmtej_sim.scenario import load_scenario, parse, ScenarioError
from fmtej_sim.sweep import (parse_vary, scenario_for, sweep_points, SweepError, task_kept,
                             within_spec)
import numpy as np
import yaml

TUNED = ('kp', 'kd', 'ki', 'e_max', 'de_max', 'fuzzy.L', 'fuzzy.L1_rate', 'fuzzy.L2_rate',
         'fuzzy.L1_accel', 'fuzzy.L2_accel')
"""The fields searched by default: the gains of Table 4, the thresholds of eq. (10) and the
membership breakpoints of the fuzzy sets (Tables 2-3)."""

REFUSED_COST = 10.0
"""The cost of a run that failed, and of a candidate the law refuses."""

SPAN = 1.5
"""How far from its starting value a field may go, in natural-log units (x e^+-1.5)."""


def run_cost(metrics: Mapping[str, Any], torque_std_nm: float) -> float:
    """Return one run's cost: log10(error / 1 mm) and the penalties of the module doc."""
    ss, std = metrics['steady_state_error_m'], metrics['torque_std_nm']
    if not (math.isfinite(ss) and math.isfinite(std)) or not task_kept(metrics):
        return REFUSED_COST
    return (math.log10(max(ss, 1e-9) / 1e-3)
            + 10.0 * max(0.0, std - torque_std_nm) / torque_std_nm)


def field_value(config: Any, field: str) -> float:
    """Return a (dotted) field of a controller configuration: ``kp``, ``fuzzy.L``."""
    for part in field.split('.'):
        config = getattr(config, part)
    return float(config)


def check_fields(controller: str, fields: Sequence[str]) -> dict[str, str]:
    """
    Return {field: node parameter} of the fields to tune, or raise SweepError naming one.

    A field must be a node parameter of the controller (tuned.yaml sets it) and positive (the
    search is in log space around it).
    """
    config = controller_config(controller)
    names = {spec.field: spec.name for spec in parameter_specs(config)}
    for field in fields:
        if field not in names:
            raise SweepError(f'--fields: {field!r} is not a node parameter of {controller}; '
                             f'choose from {sorted(names)}')
        if not field_value(config, field) > 0.0:
            raise SweepError(f'--fields: {field} is {field_value(config, field)!r} in '
                             f'{controller}; the search is around a positive value')
    return {field: names[field] for field in fields}


def evaluate(base: Mapping[str, Any], controller: str, values: Mapping[str, float],
             points: Sequence[Mapping[str, Any]], jobs: int, scheduler: Any = None
             ) -> list[dict[str, Any]] | None:
    """
    Return the metrics of each point with the controller's fields set to ``values``.

    None when the law refuses those values.
    """
    scenario = copy.deepcopy(dict(base))
    own = copy.deepcopy(scenario.get('controller_overrides') or {})
    mine = own.get(controller, {})
    for key, value in nested_fields({k: float(v) for k, v in values.items()}).items():
        mine[key] = {**mine.get(key, {}), **value} if isinstance(value, dict) else value
    scenario['controller_overrides'] = {**own, controller: mine}
    try:
        tasks = [(k, controller, scenario_for(scenario, p)) for k, p in enumerate(points)]
    except ScenarioError:
        return None
    results = execute(tasks, jobs, scheduler, chunk=max(1, len(tasks) // max(1, jobs)))
    return [results[k] for k in range(len(points))]


def summary(runs: Sequence[Mapping[str, Any]], error_m: float,
            torque_std_nm: float) -> dict[str, float]:
    """Return the robustness score, median error (mm) and median torque std of runs."""
    return {'score': sum(within_spec(m, error_m, torque_std_nm) for m in runs) / len(runs),
            'median_error_mm': float(np.median([m['steady_state_error_m'] for m in runs]))
            * 1e3,
            'median_torque_std_nm': float(np.median([m['torque_std_nm'] for m in runs])),
            'cost': float(np.mean([run_cost(m, torque_std_nm) for m in runs]))}


def tune(base: Mapping[str, Any], controller: str, train: Sequence[Mapping[str, Any]],
         generations: int, population: int, seed: int, jobs: int, torque_std_nm: float,
         scheduler: Any = None, log: Callable[[str], object] = print,
         fields: Sequence[str] = TUNED
         ) -> tuple[dict[str, float], dict[str, float], list[float]]:
    """
    Return (the starting values, the best values found, the best cost of each generation).

    CMA-ES in x = ln(value / start), bounded to +-SPAN, starting at x = 0 with sigma SPAN / 3.
    """
    from cmaes import CMA
    config = controller_config(controller)
    start = {f: field_value(config, f) for f in fields}
    cma = CMA(mean=np.zeros(len(fields)), sigma=SPAN / 3.0,
              bounds=np.array([[-SPAN, SPAN]] * len(fields)), seed=seed,
              population_size=population)
    best_x, best_cost, history = np.zeros(len(fields)), math.inf, []

    def values_of(x):
        return {f: start[f] * math.exp(v) for f, v in zip(fields, x)}
    for generation in range(generations):
        told, t0 = [], time.perf_counter()
        for _ in range(cma.population_size):
            x = cma.ask()
            runs = evaluate(base, controller, values_of(x), train, jobs, scheduler)
            cost = (REFUSED_COST if runs is None
                    else float(np.mean([run_cost(m, torque_std_nm) for m in runs])))
            told.append((x, cost))
            if cost < best_cost:
                best_x, best_cost = x, cost
        cma.tell(told)
        history.append(best_cost)
        log(f'fmtej-tune: generation {generation + 1}/{generations}: best cost '
            f'{best_cost:.3f} ({time.perf_counter() - t0:.1f} s)')
    return start, values_of(best_x), history


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; return its exit status."""
    parser = argparse.ArgumentParser(prog='fmtej-tune',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--scenario', default='case2')
    parser.add_argument('--controller', default='fmtej_rig')
    parser.add_argument('--fields', default=','.join(TUNED),
                        help='comma-separated fields to tune (node parameters of the '
                        'controller; dotted for the fuzzy breakpoints: fuzzy.L)')
    parser.add_argument('--vary', action='append', default=[], metavar='FIELD=VALUES',
                        help='the variations, as fmtej-sweep takes them')
    parser.add_argument('--train', type=int, default=6, help='training variations')
    parser.add_argument('--held-out', type=int, default=12, help='held-out variations')
    parser.add_argument('--generations', type=int, default=6)
    parser.add_argument('--population', type=int, default=8)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--duration', type=float, default=12.0, help='of each run (s)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--scheduler', metavar='tcp://HOST:8786', help='a Dask scheduler')
    parser.add_argument('--spec-error-mm', type=float, default=1.0)
    parser.add_argument('--spec-torque-std', type=float, default=0.05, help='N m')
    parser.add_argument('--out', default='results/tune')
    args = parser.parse_args(argv)
    enable_progress()
    try:
        if min(args.train, args.held_out, args.generations, args.population, args.jobs) < 1:
            raise SweepError('--train, --held-out, --generations, --population and --jobs '
                             'must be >= 1')
        if not args.vary:
            raise SweepError('give the variations to tune over: --vary FIELD=lo:hi:n ...')
        fields = tuple(f.strip() for f in args.fields.split(',') if f.strip())
        if not fields:
            raise SweepError('--fields: give at least one field to tune')
        names = check_fields(args.controller, fields)
        base = load_scenario(args.scenario)
        base['duration'] = args.duration
        base['controllers'] = [args.controller]
        parse(base)
        varies = [parse_vary(v) for v in args.vary]
        train = sweep_points(varies, args.train, args.seed)
        held_out = sweep_points(varies, args.held_out, args.seed + 1000)
        scenario_for(base, train[0])                       # a bad field, by name, now
    except (SweepError, ScenarioError) as exc:
        print(f'fmtej-tune: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    wall = time.perf_counter()
    start, best, history = tune(base, args.controller, train, args.generations,
                                args.population, args.seed, args.jobs,
                                args.spec_torque_std, args.scheduler, fields=fields)
    spec = (args.spec_error_mm * 1e-3, args.spec_torque_std)
    judged = {}
    for label, values in (('paper', start), ('tuned', best)):
        held = evaluate(base, args.controller, values, held_out, args.jobs, args.scheduler)
        if held is None:
            print(f'fmtej-tune: the law refuses the {label} values {values}', file=sys.stderr)
            return 1
        judged[label] = summary(held, *spec)
    wall = time.perf_counter() - wall
    lines = [f'# fmtej-tune: {args.controller} on {args.scenario}', '',
             f'CMA-ES over {", ".join(fields)} ({args.generations} generations of '
             f'{args.population}; {len(train)} training variations of '
             f'{", ".join(v.split("=")[0] for v in args.vary)}, {args.duration:g} s each; '
             f'{wall:.0f} s of wall time). Judged on {len(held_out)} held-out variations '
             f'(spec: error <= {args.spec_error_mm:g} mm, torque std <= '
             f'{args.spec_torque_std:g} N m).', '',
             '| values | ' + ' | '.join(fields) + ' | robustness score | median error (mm) '
             '| median torque std (N m) | mean cost |',
             '|---|' + '---|' * (len(fields) + 4)]
    for label, values in (('paper', start), ('tuned', best)):
        j = judged[label]
        lines.append(f'| {label} | ' + ' | '.join(f'{values[f]:.4g}' for f in fields)
                     + f' | {j["score"]:.3f} | {j["median_error_mm"]:.3f} | '
                     f'{j["median_torque_std_nm"]:.4f} | {j["cost"]:.3f} |')
    lines += ['', 'Best training cost per generation: '
              + ', '.join(f'{c:.3f}' for c in history)]
    (out / 'tune.md').write_text('\n'.join(lines) + '\n')
    params = {'fmtej_controller': {'ros__parameters': {
        'controller': args.controller, **{names[f]: float(best[f]) for f in fields}}}}
    (out / 'tuned.yaml').write_text(
        f'# fmtej-tune: {args.controller}, tuned on {args.scenario} (see tune.md)\n'
        + yaml.safe_dump(params, sort_keys=False))
    print('\n'.join(lines))
    print(f'fmtej-tune: tune.md and tuned.yaml (a --params-file of the controller node) in '
          f'{out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
