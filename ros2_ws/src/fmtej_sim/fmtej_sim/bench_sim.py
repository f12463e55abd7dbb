"""
Offline speed benchmark: ``fmtej-bench-sim``.

Times, side by side in one process so that the ratios hold on a noisy machine:

- one closed-loop run of a scenario (default: case 2 on the rig's arm and loop with the fuzzy
  MTEJ at a 1 ms control period) on the Python reference path
  (:func:`fmtej_sim.experiment.simulate`), and the same run compiled (:mod:`fmtej_sim.batch`):
  ``single-run real-time factor``;
- ``--batch B`` variations of it (seeds 0..B-1) compiled on ``--jobs`` processes:
  ``aggregate real-time factor`` (simulated seconds of all runs per wall-clock second);
- the per-call cost of the dynamics (H and C of eq. 1, one RK4 step of the plant, the task
  terms of eq. 3-5) and of the controller step: the sympy-derived code on floats, on numpy
  arrays of 512 arms at once (structure of arrays, per arm), compiled by numba, and the
  hand-written generator it replaced (its source read from the git history at
  :data:`GENERATOR_REV`), where the checkout has that history.

Targets (issue #16): single run >= 100x, aggregate over B = 512 >= 2000x on 2 cores.
"""

import argparse
import importlib.util
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any
from unittest import mock

from fmtej_controller import laws
from fmtej_controller.arm import chain_constants, chain_module
from fmtej_sim import batch
from fmtej_sim.experiment import simulate
from fmtej_sim.plant import LOOP_FIELDS, Plant
from fmtej_sim.runs import execute
from fmtej_sim.scenario import apply_override, load_scenario, parse, ScenarioError
import numpy as np

GENERATOR_REV = '33b7bb7'
"""The last commit with the hand-written source generator in fmtej_controller/arm.py."""


def _per_call_us(fn, calls):
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def _legacy_arm_module(rev):
    """Return the arm module of commit ``rev`` (the generator), or None without that history."""
    root = Path(__file__).resolve()
    for parent in root.parents:
        if (parent / '.git').exists():
            break
    else:
        return None
    try:
        text = subprocess.run(['git', '-C', str(parent), 'show',
                               f'{rev}:ros2_ws/src/fmtej_controller/fmtej_controller/arm.py'],
                              capture_output=True, text=True, check=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    path = Path(tempfile.mkdtemp(prefix='fmtej-generator-')) / 'legacy_arm.py'
    path.write_text(text)
    spec = importlib.util.spec_from_file_location('fmtej_legacy_arm', path)
    module = importlib.util.module_from_spec(spec)
    sys.modules['fmtej_legacy_arm'] = module      # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _numba_costs(arm, x, drive, visc, calls):
    """Per-call us of dynamics, RK4 and task terms compiled by numba (timed inside numba)."""
    import numba
    chain = chain_module(arm.n, arm.gravity != 0.0)
    k = np.array(chain_constants(arm))
    dyn, rk4 = numba.njit(chain.dynamics), numba.njit(chain.rk4_0)
    task = numba.njit(getattr(chain, 'task_terms_0_' + 'xy'[arm.task_rows[0]]))

    # Each call's input depends on the loop index, so the compiler cannot hoist the call.
    @numba.njit
    def loop_dyn(q, qd, k, n):
        s = 0.0
        for i in range(n):
            H, C = dyn((q[0], q[1] + i * 1e-9), qd, k)
            s += H[0] + C[0]
        return s

    @numba.njit
    def loop_rk4(x, drive, visc, k, n):
        s = 0.0
        for i in range(n):
            y = rk4((x[0], x[1] + i * 1e-9, x[2], x[3]), drive, visc, 1e-3, k)
            s += y[0]
        return s

    @numba.njit
    def loop_task(q, k, n):
        s = 0.0
        for i in range(n):
            xs, J, ja = task((q[0], q[1] + i * 1e-9), k)
            s += ja[0]
        return s

    q, qd = (x[0], x[1]), (x[2], x[3])
    out = {}
    for name, fn in (('dynamics', lambda n: loop_dyn(q, qd, k, n)),
                     ('rk4', lambda n: loop_rk4(tuple(x), tuple(drive), tuple(visc), k, n)),
                     ('task', lambda n: loop_task(q, k, n))):
        fn(10)
        start = time.perf_counter()
        fn(calls)
        out[name] = (time.perf_counter() - start) / calls * 1e6
    return out


def dynamics_table(params: Any, controller: Any, q: list[float], qd: list[float], ref: Any,
                   calls: int = 20000) -> list[str]:
    """Return the lines of the per-call cost table (us)."""
    arm = params.arm
    x = list(q) + list(qd)
    drive, visc = [0.2, 0.0], list(params.viscous)
    from fmtej_controller import arm as arm_mod
    derived = {
        'dynamics': _per_call_us(lambda: arm_mod.dynamics_lists(arm, q, qd), calls),
        'rk4': _per_call_us(lambda: arm_mod.rk4_lists(arm, x, drive, visc, 1e-3), calls),
        'task': _per_call_us(lambda: arm_mod.task_terms_lists(arm, q), calls),
        'controller': _per_call_us(lambda: controller.compute(q, qd, ref), calls // 4),
    }
    compiled = _numba_costs(arm, x, drive, visc, calls * 10)
    # The same functions on numpy arrays of B arms at once (structure of arrays), per arm.
    B = 512
    xa, qa, qda = ([np.full(B, v) for v in values] for values in (x, q, qd))
    da, va = [np.full(B, v) for v in drive], [np.full(B, v) for v in visc]
    arrays = {
        'dynamics': _per_call_us(lambda: arm_mod.dynamics_lists(arm, qa, qda), calls // 20) / B,
        'rk4': _per_call_us(lambda: arm_mod.rk4_lists(arm, xa, da, va, 1e-3), calls // 20) / B,
        'task': _per_call_us(lambda: arm_mod.task_terms_lists(arm, qa), calls // 20) / B,
    }
    legacy = _legacy_arm_module(GENERATOR_REV)
    old = {}
    if legacy is not None:
        old_arm = legacy.PlanarArm(lengths=arm.lengths, com=arm.com, masses=arm.masses,
                                   inertias=arm.inertias, active=arm.active, task=arm.task,
                                   gravity=arm.gravity)
        old = {
            'dynamics': _per_call_us(lambda: legacy.dynamics_lists(old_arm, q, qd), calls),
            'rk4': _per_call_us(lambda: legacy.rk4_lists(old_arm, x, drive, visc, 1e-3), calls),
            'task': _per_call_us(lambda: legacy.task_terms_lists(old_arm, q), calls),
        }
        # The same controller on the generator's task terms and dynamics.
        with mock.patch.object(laws, 'task_terms_lists',
                               lambda _, qq: legacy.task_terms_lists(old_arm, qq)), \
                mock.patch.object(laws, 'dynamics_lists',
                                  lambda _, qq, ww: legacy.dynamics_lists(old_arm, qq, ww)):
            old['controller'] = _per_call_us(lambda: controller.compute(q, qd, ref),
                                             calls // 4)
    names = {'dynamics': 'H(q), C(q, qd) of eq. (1)', 'rk4': 'one RK4 step of the plant',
             'task': 'task terms x, J, Ja~ of eq. (3)-(5)', 'controller': 'controller step'}
    head = f'generator ({GENERATOR_REV})' if old else 'generator (no git history here)'
    lines = ['per-call cost (us)        | sympy-derived: Python floats | numpy arrays, per arm '
             f'of {B} | numba | {head}']
    for key, label in names.items():
        lines.append(f'  {label:<36} | {derived[key]:8.3f} | '
                     + ' | '.join(f'{table[key]:8.3f}' if key in table else '     n/a'
                                  for table in (arrays, compiled, old)))
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; return its exit status."""
    parser = argparse.ArgumentParser(prog='fmtej-bench-sim',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--scenario', default='case2')
    parser.add_argument('--controller', default='fmtej')
    parser.add_argument('--plant', default=None, help="plant preset (default: the scenario's)")
    parser.add_argument('--set', action='append', default=[], dest='overrides')
    parser.add_argument('--repeat', type=int, default=3, help='closed-loop runs (median shown)')
    parser.add_argument('--batch', type=int, default=512, help='variations of the aggregate '
                        'run (0: none)')
    parser.add_argument('--jobs', type=int, default=2, help='processes of the aggregate run')
    args = parser.parse_args(argv)

    try:
        source = load_scenario(args.scenario)
        if args.plant:
            source['plant'] = args.plant
        for assignment in args.overrides:
            apply_override(source, assignment)
        source['controllers'] = [args.controller]
        scenario = parse(source)
    except ScenarioError as exc:
        print(f'fmtej-bench-sim: {exc}', file=sys.stderr)
        return 2
    why = batch.unsupported(scenario, args.controller)
    if why is not None:
        print(f'fmtej-bench-sim: {why}', file=sys.stderr)
        return 2

    factors = []
    for _ in range(args.repeat):
        _, metrics, params, controller = simulate(scenario, args.controller)
        factors.append(metrics['real_time_factor'])
    factor = statistics.median(factors)
    dt, duration = scenario.control_period, scenario.duration
    task = [('run', args.controller, scenario)]
    compile_start = time.perf_counter()
    batch.prepare(task)
    compile_s = time.perf_counter() - compile_start
    compiled = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        done, left = batch.run_tasks(task)
        compiled.append(duration / (time.perf_counter() - start))
        assert not left, 'the compiled run stopped'
    single = statistics.median(compiled)

    loop = ('ideal loop' if all(getattr(params, f) == 0.0 for f in LOOP_FIELDS) else
            f'loop: shoulder {params.shoulder_rate_hz:g} Hz / {params.shoulder_latency_s * 1e3:g} '
            f'ms, elbow {params.elbow_rate_hz:g} Hz / {params.elbow_latency_s * 1e3:g} ms, '
            f'actuation {params.actuation_delay_s * 1e3:g} ms')
    print(f'scenario {scenario.name}, plant {scenario.plant_label}, controller '
          f'{args.controller}, control period {dt * 1e3:g} ms, {duration:g} s simulated, '
          f'{params.substeps} RK4 substeps; {loop}')
    print(f'python closed loop (the reference): {factor:.1f}x faster than real time (median of '
          f'{args.repeat}: ' + ', '.join(f'{f:.1f}' for f in factors)
          + f'), {dt / factor * 1e6:.1f} us per control tick, '
          f'{metrics["law_steps"] / duration:g} law steps per simulated second')
    print(f'compiled closed loop: compiled in {compile_s:.1f} s; runs '
          + ', '.join(f'{f:.0f}x' for f in compiled))
    print(f'single-run real-time factor: {single:.0f}  ({single / factor:.0f} times the python '
          f'loop; target >= 100: {"met" if single >= 100 else "NOT met"})')
    if args.batch > 0:
        tasks = []
        for seed in range(args.batch):
            varied = dict(source, seed=seed)
            tasks.append((seed, args.controller, parse(varied)))
        start = time.perf_counter()
        results = execute(tasks, args.jobs, chunk=max(1, args.batch // (4 * args.jobs)))
        wall = time.perf_counter() - start
        aggregate = args.batch * duration / wall
        ss = np.array([results[s]['steady_state_error_m'] for s in range(args.batch)]) * 1e3
        print(f'batch: {args.batch} variations (seeds 0..{args.batch - 1}) of {duration:g} s on '
              f'{args.jobs} processes in {wall:.1f} s (steady-state error median '
              f'{np.median(ss):.3f} mm, worst {np.max(ss):.3f} mm)')
        print(f'aggregate real-time factor: {aggregate:.0f}  ({aggregate / factor:.0f} times one '
              f'python loop; target >= 2000: {"met" if aggregate >= 2000 else "NOT met"})')
    plant = Plant(params, scenario.q0, scenario.qd0)
    controller.reset()
    q, qd = plant.measure()
    ref = scenario.trajectory.sample(0.5)
    controller.compute(q, qd, ref)
    for line in dynamics_table(params, controller, q, qd, ref):
        print(line)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
