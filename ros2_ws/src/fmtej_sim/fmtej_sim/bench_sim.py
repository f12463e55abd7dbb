"""
Offline speed benchmark: ``fmtej-bench-sim``.

Times one closed-loop run of a scenario (default: case 2 with the fuzzy MTEJ at a 1 ms control
period) and, side by side in the same process, the plant step and the controller step alone, so
the figures can be compared on a noisy machine. Prints the real-time factor (simulated seconds
per wall-clock second; the goal for case 2 at 1 ms is >= 20x).
"""

import argparse
import statistics
import sys
import time

from fmtej_sim.experiment import simulate
from fmtej_sim.plant import LOOP_FIELDS, Plant
from fmtej_sim.scenario import apply_override, load_scenario, parse, ScenarioError


def _per_call_us(fn, calls):
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='fmtej-bench-sim',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--scenario', default='case2')
    parser.add_argument('--controller', default='fmtej')
    parser.add_argument('--plant', default=None, help="plant preset (default: the scenario's)")
    parser.add_argument('--set', action='append', default=[], dest='overrides')
    parser.add_argument('--repeat', type=int, default=3, help='closed-loop runs (median shown)')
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

    factors = []
    for _ in range(args.repeat):
        _, metrics, params, controller = simulate(scenario, args.controller)
        factors.append(metrics['real_time_factor'])
    factor = statistics.median(factors)

    dt, duration = scenario.control_period, scenario.duration
    plant = Plant(params, scenario.q0, scenario.qd0)
    controller.reset()
    q, qd = plant.measure()
    ref = scenario.trajectory.sample(0.5)
    calls = 5000
    plant_us = _per_call_us(lambda: plant.step([0.2] * params.arm.a, dt), calls)
    ctrl_us = _per_call_us(lambda: controller.compute(q, qd, ref), calls)
    step_us = dt / factor * 1e6

    loop = ('ideal loop' if all(getattr(params, f) == 0.0 for f in LOOP_FIELDS) else
            f'loop: shoulder {params.shoulder_rate_hz:g} Hz / {params.shoulder_latency_s * 1e3:g} '
            f'ms, elbow {params.elbow_rate_hz:g} Hz / {params.elbow_latency_s * 1e3:g} ms, '
            f'actuation {params.actuation_delay_s * 1e3:g} ms')
    print(f'scenario {scenario.name}, plant {scenario.plant_label}, controller '
          f'{args.controller}, control period {dt * 1e3:g} ms, {duration:g} s simulated, '
          f'{params.substeps} RK4 substeps; {loop}')
    print(f'closed loop: {factor:.1f}x faster than real time (median of {args.repeat}: '
          + ', '.join(f'{f:.1f}' for f in factors) + f'), {step_us:.1f} us per control tick, '
          f'{metrics["law_steps"] / duration:g} law steps per simulated second')
    print(f'  plant step alone: {plant_us:.1f} us; controller step alone: {ctrl_us:.1f} us')
    print(f'goal >= 20x: {"met" if factor >= 20 else "NOT met"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
