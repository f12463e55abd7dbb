"""The sample-to-command delay the plant node and the emulated drive report
(fmtej_sim.actuation)."""

import pytest

from fmtej_sim.actuation import ActuationDelays, delay_summary


def test_each_command_counts_once_against_the_newest_sample():
    d = ActuationDelays()
    d.command(now=0.5)                 # no sample yet: nothing to measure
    d.sample(now=1.0)
    d.sample(now=1.010)                # a sample the command did not wait for
    d.command(now=1.013)
    d.command(now=1.015)               # a second command for the same sample
    d.sample(now=1.020)
    d.command(now=1.0215)
    assert d.take() == pytest.approx([0.003, 0.0015])
    assert d.take() == []


def test_the_summary_gives_milliseconds_and_the_count():
    s = delay_summary([0.001 * k for k in range(1, 11)])
    assert s['actuation_delays'] == 10
    assert s['actuation_delay_p50_ms'] == pytest.approx(5.5)
    assert s['actuation_delay_max_ms'] == pytest.approx(10.0)
    assert s['actuation_delay_p90_ms'] == pytest.approx(9.1)
    assert delay_summary([]) == {'actuation_delays': 0}
