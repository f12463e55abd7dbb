"""Multi-process: ``fmtej-bench-graph`` prints a row for the floor (``echo``) and for a law
(issue #13, item 3). A benchmark asserts no timing; this checks that each row is measured
(figures from the node's own /diagnostics) and that they are consistent: the sample's arrival is
part of the latency to the command, never more than it. Inside scripts/test.sh's loopback-only
network namespace."""

import math

import pytest

pytest.importorskip('rclpy')

from fmtej_sim import bench_graph  # noqa: E402


def test_the_bench_measures_the_echo_floor_beside_a_law(capsys):
    assert bench_graph.main(['--seconds', '1.5', '--executors', 'events', '--triggers',
                             'sample', 'timer', '--rates', '1000', '--controllers', 'echo',
                             'fmtej']) == 0
    out = capsys.readouterr()
    rows = [line.split() for line in out.out.splitlines()
            if line.split()[:1] in (['echo'], ['fmtej'])]
    # The echo once per executor (it has no timer), the law once per trigger.
    assert [(r[0], r[2]) for r in rows] == [('echo', 'sample'), ('fmtej', 'sample'),
                                            ('fmtej', 'timer')], out
    index = {c: 4 + k for k, c in enumerate(bench_graph.COLUMNS)}
    for row in rows:
        # The plant's rate needs two of its once-a-second diagnostics inside the window: not
        # asked of so short a run. Every figure of the node's own is.
        figures = {c: float(row[i]) for c, i in index.items() if c != 'plant_rate_hz'}
        assert all(math.isfinite(v) for v in figures.values()), row
        arrival = figures['shoulder_arrival_latency_p50_ms']
        assert 0.0 < arrival <= figures['shoulder_latency_p50_ms'], row
        assert figures['shoulder_latency_p50_ms'] <= figures['shoulder_latency_p99_ms'], row
        assert row[-1] == 'met' and row[-2] in ('targets', 'NOT'), row   # the verdict
