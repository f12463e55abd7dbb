"""
``fmtej-bench-graph``: the controller node's rate and latency benchmark.

Does the controller node hold its rate, and with what latency?

For each controller, executor, trigger and control rate it starts the plant node in real time
(1 kHz, rig arm, the ideal loop: a shoulder and an elbow sample every millisecond, no modelled
latency, so what is measured is the node's own) and the controller node as processes, lets
them run, and reads the controller's own timing figures from its last ``/diagnostics`` message
(:class:`fmtej_controller.controller_node.TimingStats`) beside the plant's own step rate (from
its ``/diagnostics`` step counts: with ``trigger: sample`` the controller cannot step faster
than the samples come): the achieved rate of its control ticks, the period's std, p99 and max,
and the sample-to-command latency (command publication minus the shoulder sample's stamp) p50
and p99, with the part of it before the controller had the sample (the shoulder sample's
arrival, stamp to callback: the plant's publish, the transport and the executor's wake, which
the controller cannot shorten), beside issue #13's targets (rate >= 990 Hz, p50 <= 0.3 ms,
p99 <= 1 ms at 1 kHz). ``trigger``: ``timer`` steps on the control timer, ``sample`` in the
shoulder sample's callback. ``--controllers`` picks the laws (default: the node's
``fmtej_rig``, whose observer integrates the arm model at every step, and the paper's
``fmtej``) and ``echo`` (:mod:`fmtej_sim.echo_node`: no law, each shoulder sample answered at
once with a zero torque, once per executor: the floor that the transport, the executor and one
publication leave under any law). ``--realtime-priority N`` runs both nodes' own threads
under SCHED_FIFO (:func:`fmtej_sim.graph.realtime_prefix`), as a rig's control loop runs.
Real time, not sim time: jitter is a wall-clock property (and the events executor runs no
sim-time timers). A benchmark, not a
test: it prints figures and asserts nothing. Run it under scripts/isolate.sh (it starts ROS
processes).
"""

import argparse
from collections.abc import Sequence
import itertools
import sys
import time

from fmtej_controller.laws import LAW_NAMES, VARIANT_NAMES
from fmtej_controller.node_runner import EXECUTORS
from fmtej_sim.graph import realtime_prefix, start_node, stop_process

COLUMNS = ('plant_rate_hz', 'rate_hz', 'period_std_ms', 'period_p99_ms', 'period_max_ms',
           'shoulder_latency_p50_ms', 'shoulder_latency_p99_ms',
           'shoulder_arrival_latency_p50_ms', 'shoulder_arrival_latency_p99_ms')


ECHO = 'echo'
"""The ``--controllers`` name of the floor: :mod:`fmtej_sim.echo_node` in the controller's
place."""

TARGETS = {'rate_hz': ('>=', 990.0), 'shoulder_latency_p50_ms': ('<=', 0.3),
           'shoulder_latency_p99_ms': ('<=', 1.0)}
"""Issue #13's figures for the controller beside the real-time plant at 1 kHz."""


def _width(column):
    return max(24, len(column))


def _target(column):
    if column not in TARGETS:
        return ''
    op, value = TARGETS[column]
    return f'{op} {value:g}'


def measure(executor: str, rate_hz: float, seconds: float, trigger: str = 'timer',
            prefix: Sequence[str] = (), controller: str = 'fmtej_rig') -> dict[str, float]:
    """
    {diagnostic key: float} of one run, or raise RuntimeError with the nodes' output.

    ``prefix``: the command both nodes run under (:func:`fmtej_sim.graph.realtime_prefix`'s, for
    SCHED_FIFO).
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    if controller == ECHO:
        status_name = 'fmtej_echo'
        proc = start_node('fmtej_sim', 'echo_node', ['-p', f'executor:={executor}'],
                          prefix=prefix)
    else:
        status_name = 'fmtej_controller'
        proc = start_node('fmtej_controller', 'controller_node', [
            '-p', f'executor:={executor}', '-p', f'control_rate_hz:={rate_hz}',
            '-p', f'trigger:={trigger}', '-p', f'controller:={controller}'], prefix=prefix)
    plant = start_node('fmtej_sim', 'plant_node', ['-p', 'sim_time:=false',
                                                   '-p', f'executor:={executor}',
                                                   '-p', "plant_overrides:='{loop: ideal}'"],
                       prefix=prefix)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('fmtej_bench_graph', context=context)
    last: dict[str, str] = {}
    plant_steps: list[tuple[float, int]] = []

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name == status_name and status.message == 'running':
                last.clear()
                last.update({kv.key: kv.value for kv in status.values})
            elif status.name == 'fmtej_plant' and last:
                values = {kv.key: kv.value for kv in status.values}
                plant_steps.append((time.monotonic(), int(values['steps'])))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    spinner = SingleThreadedExecutor(context=context)
    spinner.add_node(node)
    try:
        # Warm up until the loop runs, then measure over a fresh window of ``seconds``.
        deadline = time.monotonic() + 30.0
        while not last:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError('the loop did not start:\n' + stop_process(proc)
                                   + stop_process(plant))
            spinner.spin_once(timeout_sec=0.1)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            spinner.spin_once(timeout_sec=0.1)
    finally:
        spinner.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_process(proc)
        stop_process(plant)
    figures = {key: float(value) for key, value in last.items() if key != 'controller'}
    if len(plant_steps) >= 2:     # the plant's own step rate over the measuring window
        (t0, n0), (t1, n1) = plant_steps[0], plant_steps[-1]
        figures['plant_rate_hz'] = (n1 - n0) / (t1 - t0)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='fmtej-bench-graph',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--executors', nargs='+', default=[e for e in EXECUTORS if e != 'auto'],
                        choices=EXECUTORS)
    parser.add_argument('--rates', nargs='+', type=float, default=[500.0, 1000.0])
    parser.add_argument('--triggers', nargs='+', default=['timer', 'sample'],
                        choices=['timer', 'sample'])
    parser.add_argument('--controllers', nargs='+', default=[ECHO, 'fmtej_rig', 'fmtej'],
                        choices=(ECHO, *LAW_NAMES, *VARIANT_NAMES),
                        help=f'the laws to run, and {ECHO!r}: the floor, no law (one row per '
                        'executor, answering each sample at once)')
    parser.add_argument('--seconds', type=float, default=8.0,
                        help='measuring time per run after the loop has started (s); the '
                        'controller keeps its last 2000 periods')
    parser.add_argument('--realtime-priority', type=int, default=None, metavar='N',
                        help="run the plant's and the controller's own threads under "
                        'SCHED_FIFO priority N (1-99; needs root or CAP_SYS_NICE), as a rig '
                        'runs its control loop')
    args = parser.parse_args(argv)
    prefix: tuple[str, ...] = ()
    if args.realtime_priority is not None:
        realtime, why = realtime_prefix(args.realtime_priority)
        if realtime is None:
            parser.error(f'--realtime-priority: {why}')
        prefix = realtime
    print('controller node beside a real-time 1 kHz plant node (rig arm, ideal loop), '
          "figures from the controller's /diagnostics (last 2000 steps)"
          + ('' if args.realtime_priority is None else
             f'; both nodes under SCHED_FIFO priority {args.realtime_priority}'))
    print(f'{"controller":10s} {"executor":16s} {"trigger":8s} {"nominal":>8s} '
          + ' '.join(f'{c:>{_width(c)}s}' for c in COLUMNS))
    print(f'{"target (1 kHz)":27s} {"":8s} {"":>8s} ' + ' '.join(
        f'{_target(c):>{_width(c)}s}' for c in COLUMNS))
    grid = itertools.product(args.controllers, args.executors, args.triggers, args.rates)
    # The echo has no timer and no rate of its own: one row per executor, on the samples.
    runs = dict.fromkeys((c, e, 'sample', 1000.0) if c == ECHO else (c, e, t, r)
                         for c, e, t, r in grid)
    for controller, executor, trigger, rate in runs:
        row = f'{controller:10s} {executor:16s} {trigger:8s} {rate:8.0f} '
        try:
            figures = measure(executor, rate, args.seconds, trigger, prefix, controller)
        except RuntimeError as exc:
            print(row + f'failed: {exc}', file=sys.stderr)
            continue
        met = ''
        if rate == 1000.0:
            met = ('  targets met' if all(
                (figures.get(c, float('nan')) >= v) if op == '>=' else
                (figures.get(c, float('nan')) <= v) for c, (op, v) in TARGETS.items())
                else '  targets NOT met')
        print(row + ' '.join(f'{figures.get(c, float("nan")):{_width(c)}.3f}'
                             for c in COLUMNS) + met, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
