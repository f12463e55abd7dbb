"""The controller's input flood guard (fmtej_controller.sampling.InputGuard, issue #13), on a
fake clock: what it admits, drops and counts, and when it calls a flood."""

import pytest

from clocks import ManualClock
from fmtej_controller.sampling import input_report, InputGuard


def test_a_sensor_at_its_rate_and_its_bursts_pass_untouched():
    clock = ManualClock()
    guard = InputGuard(2000.0, clock=clock)
    for k in range(1, 1001):                  # 1 kHz for 1 s, sequence numbers 1..1000
        clock.t = k * 1e-3
        assert guard.admit(k)
    clock.t += 0.02                            # a 20 ms stall, then 20 samples at once
    for k in range(1001, 1021):
        assert guard.admit(k)
    window = guard.window()
    assert guard.dropped == guard.skipped == 0 and not window.flood
    assert window.published_hz == pytest.approx(1020 / 1.02)


def test_a_flood_is_cut_to_the_limit_and_reported():
    clock = ManualClock()
    guard = InputGuard(2000.0, clock=clock)
    admitted = 0
    for k in range(40000):                     # 40 k msg/s for 1 s, every one taken
        clock.t = k / 40000
        admitted += guard.admit(k + 1)
    # The limit's rate over the second, plus the bucket it starts with (0.05 s of it).
    assert admitted == pytest.approx(2000 + 100, abs=2)
    window = guard.window()
    assert window.flood and window.dropped == 40000 - admitted
    assert window.published_hz == pytest.approx(40000, rel=1e-3)
    assert window.taken_hz == pytest.approx(40000, rel=1e-3)


def test_what_dds_overwrote_is_counted_from_the_sequence_numbers():
    """The executor takes a message now and then while the publisher sends 40 k/s: the
    sequence numbers tell the flood's size though the guard saw few of them."""
    clock = ManualClock()
    guard = InputGuard(2000.0, clock=clock)
    for k in range(1, 1001):                   # taken at 1 kHz, each 40th of the sequence
        clock.t = k * 1e-3
        assert guard.admit(40 * k)
    window = guard.window()
    assert window.dropped == 0 and window.skipped == 40 * 1000 - 1000 - 39
    assert window.flood and window.published_hz > 30000
    # The next window, at the sensor's own rate again: no flood.
    for k in range(1, 501):
        clock.t = 1.0 + k * 1e-3
        guard.admit(40000 + k)
    assert not guard.window().flood


def test_without_a_limit_everything_is_taken_and_no_flood_is_called():
    clock = ManualClock()
    guard = InputGuard(0.0, clock=clock)
    for k in range(10000):
        clock.t = k * 1e-5
        assert guard.admit(k + 1)
    assert not guard.window().flood and guard.dropped == 0


def test_a_second_publisher_or_a_restart_is_not_counted_as_a_gap():
    guard = InputGuard(2000.0, clock=ManualClock())
    for sequence in (5, 6, 7, 1, 2, 3):       # a restarted publisher counts from 1 again
        guard.admit(sequence)
    assert guard.skipped == 0
    guard.admit(None)                          # an RMW that gives no sequence numbers
    assert guard.skipped == 0


def test_the_report_names_each_topic_and_warns_only_for_the_flooded_one():
    clock = ManualClock()
    quiet, flooded = InputGuard(2000.0, clock=clock), InputGuard(2000.0, clock=clock)
    for k in range(1, 101):                   # 0.1 s: 100 quiet samples, 2000 flooded ones
        clock.t = k * 1e-3
        assert quiet.admit(k)
        for j in range(20):
            flooded.admit(20 * k + j)
    values, floods = input_report({'joint_states': quiet, 'vision/joint_states': flooded})
    assert values['joint_states_dropped'] == 0 and values['joint_states_published_hz'] < 1100
    assert values['vision_joint_states_dropped'] == flooded.dropped > 1000
    assert len(floods) == 1 and floods[0].startswith('input flood on vision/joint_states: ')
    assert 'over max_input_rate_hz 2000' in floods[0]
