"""
Benchmark: fast fuzzy gain tuner against scikit-fuzzy's ControlSystemSimulation.compute().

Console script ``fmtej-bench-fuzzy``. Both evaluate the same seeded random inputs (e in m, e' in
m/s, e'' in m/s^2), drawn log-uniformly in magnitude from well inside the smallest breakpoint to
well beyond the largest, so every membership region and rule is exercised. Prints the time per
call of each (wall clock, including the Python call and, for scikit-fuzzy, setting the three
inputs), their ratio, and the largest |difference| of D1 and D2 over the inputs both evaluated.
"""

import argparse
from collections.abc import Callable, Sequence
import math
import random
import sys
import time

from fmtej_controller.fuzzy import FuzzyGainTuner, FuzzyParams


def random_inputs(params: FuzzyParams, count: int, seed: int) -> list[tuple[float, float, float]]:
    """
    ``count`` seeded (e, de, dde) triples covering all membership regions of ``params``.

    Each magnitude is log-uniform between 0.1 x the inner and 3 x the outer breakpoint, with a
    random sign; one input in 20 is exactly 0 (a breakpoint of the D1 and D2 symmetries).
    """
    rng = random.Random(seed)

    def draw(inner, outer):
        if rng.random() < 0.05:
            return 0.0
        magnitude = math.exp(rng.uniform(math.log(0.1 * inner), math.log(3.0 * outer)))
        return magnitude if rng.random() < 0.5 else -magnitude

    p = params
    return [(draw(p.L, p.L), draw(p.L1_rate, p.L2_rate), draw(p.L1_accel, p.L2_accel))
            for _ in range(count)]


def time_per_call(evaluate: Callable[[float, float, float], tuple[float, float]],
                  inputs: Sequence[tuple[float, float, float]]
                  ) -> tuple[float, list[tuple[float, float]]]:
    """Mean wall time of ``evaluate(*x)`` over ``inputs`` (s) and the list of results."""
    results: list[tuple[float, float]] = []
    append = results.append
    start = time.perf_counter()
    for x in inputs:
        append(evaluate(*x))
    return (time.perf_counter() - start) / len(inputs), results


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='fmtej-bench-fuzzy',
        description='Time the fast fuzzy gain tuner against scikit-fuzzy on the same inputs.')
    parser.add_argument('--calls', type=int, default=20000,
                        help='fast-path calls (default: %(default)s)')
    parser.add_argument('--ref-calls', type=int, default=200,
                        help='scikit-fuzzy calls, on the first inputs (default: %(default)s)')
    parser.add_argument('--seed', type=int, default=0, help='input seed (default: %(default)s)')
    parser.add_argument('--output-spread', type=float, default=FuzzyParams.output_spread,
                        help='FuzzyParams.output_spread (default: %(default)s)')
    parser.add_argument('--output-points', type=int, default=20001,
                        help='samples of each scikit-fuzzy output universe '
                             '(default: %(default)s)')
    args = parser.parse_args(argv)
    if args.calls < 1 or args.ref_calls < 1:
        parser.error('--calls and --ref-calls must be >= 1')

    # Imported here so that the fast path's users never pay for scikit-fuzzy and networkx.
    from fmtej_controller.fuzzy_reference import SkfuzzyReference

    params = FuzzyParams(output_spread=args.output_spread)
    inputs = random_inputs(params, max(args.calls, args.ref_calls), args.seed)
    tuner = FuzzyGainTuner(params)
    reference = SkfuzzyReference(params, output_points=args.output_points)

    fast_s, fast = time_per_call(tuner.evaluate, inputs[:args.calls])
    ref_s, ref = time_per_call(reference.evaluate, inputs[:args.ref_calls])
    if args.calls < args.ref_calls:
        fast = [tuner.evaluate(*x) for x in inputs[:args.ref_calls]]
    d1_err = max(abs(f[0] - r[0]) for f, r in zip(fast, ref))
    d2_err = max(abs(f[1] - r[1]) for f, r in zip(fast, ref))

    print(f'fuzzy gain tuner, output_spread={params.output_spread}, seed={args.seed}')
    print(f'fast path  FuzzyGainTuner.evaluate:              {fast_s * 1e6:12.2f} us/call '
          f'({args.calls} calls)')
    print(f'reference  skfuzzy inputs + Simulation.compute(): {ref_s * 1e6:12.2f} us/call '
          f'({args.ref_calls} calls, {args.output_points}-point output universes)')
    print(f'ratio reference / fast: {ref_s / fast_s:.0f}x')
    print(f'largest |D1 fast - D1 reference|: {d1_err:.3e}')
    print(f'largest |D2 fast - D2 reference|: {d2_err:.3e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
