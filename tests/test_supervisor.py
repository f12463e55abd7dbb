"""The controller node's rules without ROS (fmtej_controller.supervisor): holds, refusals, the
watchdog and the reference, against a real law on the Table-5 arm."""

import math
import re

import pytest

from fmtej_controller.arm import forward_kinematics, uniform_arm
from fmtej_controller.laws import law_config, TaskSpaceController
from fmtej_controller.safety import JointLimits
from fmtej_controller.sampling import SampledController, stamp_problem
from fmtej_controller.supervisor import (law_step_pace, LockstepTicks, ReferenceSource,
                                         Supervisor, TimingStats)
from fmtej_controller.trajectories import PAPER_TRAJECTORIES

from clocks import ManualClock

ARM = uniform_arm((0.5, 0.5), (0.5, 0.5))
Q = [-0.68, 1.57]
STALE = 0.05


def make(trajectory='case2', lockstep=False, limits=None, pace=None, law='fmtej'):
    clock, steady = ManualClock(100.0), ManualClock(5.0)
    law = TaskSpaceController(ARM, law_config(law, dt=0.001))
    sampled = SampledController(law, 0.001)
    ref = ReferenceSource(PAPER_TRAJECTORIES[trajectory]() if trajectory else None, ARM)
    sup = Supervisor(sampled, ref, ('shoulder', 'elbow'), clock, steady, STALE, 10.0,
                     lockstep=lockstep, limits=limits, pace=pace)
    return sup, clock, steady


def sample(sup, clock, stamp, q=Q, qd=(0.0, 0.0)):
    """Both joints sampled at ``stamp`` (s), received at the clock's time."""
    ns = int(round(stamp * 1e9))
    sup.store(['shoulder'], [q[0]], [qd[0]], ns)
    sup.store(['elbow'], [q[1]], [qd[1]], ns)


def test_a_fresh_sample_steps_the_law_once_and_a_repeated_tick_does_nothing():
    sup, clock, _ = make()
    sample(sup, clock, 100.0)
    first = sup.tick(100.0)
    assert first.out is not None and not first.zero and sup.status == 'running'
    assert sup.tick(100.0001) == (None, False, False)        # no new sample: nothing
    clock.t = 100.001
    sample(sup, clock, 100.001)
    assert sup.tick(100.001).out is not None


def test_missing_and_stale_samples_hold_with_zero_repeated_at_the_hold_interval():
    sup, clock, steady = make()
    held = sup.tick(100.0)
    assert held.zero and 'no shoulder measurement' in sup.status
    steady.t += 0.005
    assert not sup.tick(100.005).zero          # within 20 ms: the zero is not repeated
    steady.t += 0.02
    assert sup.tick(100.025).zero
    sample(sup, clock, 100.0)
    assert sup.tick(100.0).out is not None
    clock.t = 100.0 + STALE + 0.01               # the samples are now older than the timeout
    result = sup.tick(clock.t)
    assert result.zero and 'stale' in sup.status and sup.last_tau is None


def test_in_lockstep_every_held_tick_carries_its_zero():
    sup, _, _ = make(lockstep=True)
    assert all(sup.tick(100.0 + k * 1e-3).zero for k in range(5))


def test_a_stamp_jumping_beyond_the_stale_timeout_is_refused_and_the_next_good_one_steps():
    sup, clock, _ = make()
    sample(sup, clock, 100.0)
    assert sup.tick(100.0).out is not None
    clock.t = 100.001
    sample(sup, clock, 100.2)
    refused = sup.tick(100.001)
    assert refused.zero and refused.refused and 'more than' in sup.status
    clock.t = 100.002
    sample(sup, clock, 100.201)
    recovered = sup.tick(100.002)
    assert recovered.out is not None and sup.status == 'running'
    # Nothing was integrated over the bad stamp: the step after it is a first step.
    assert math.isfinite(recovered.out.internals['integral'][0])
    assert abs(recovered.out.internals['integral'][0]) < 1e-3


def _law_state(sup):
    law = sup.sampled.controller
    return law.accumulators(), list(law._filtered), list(sup.sampled.q), sup.sampled.stamps[:]


@pytest.mark.parametrize('names, positions, velocities, ns, why', [
    (['shoulder'], [math.inf], [0.0], 100_002_000_000, 'not finite'),
    (['elbow'], [1.57], [math.nan], 100_002_000_000, 'not finite'),
    (['shoulder'], [], [], 100_002_000_000, '0 positions'),
    (['shoulder', 'elbow'], [0.1], [0.0, 0.0], 100_002_000_000, '1 positions'),
    (['gripper'], [0.1], [0.0], 100_002_000_000, 'names none of the joints'),
    (['shoulder', 'shoulder'], [0.1, 0.2], [0.0, 0.0], 100_002_000_000, 'named twice'),
    (['shoulder'], [-0.68], [0.0], 0, 'unset stamp'),
    (['shoulder'], [-0.68], [0.0], 100_001_000_000, 'not newer than the newest'),
    (['elbow'], [1.57], [0.0], 99_000_000_000, 'not newer than the newest'),
])
@pytest.mark.parametrize('law', ['fmtej', 'fmtej_rig'])
def test_a_bad_measurement_is_refused_at_the_door_and_touches_no_state(
        names, positions, velocities, ns, why, law):
    """Issue #25: refused before it reaches the samples, the observer (fmtej_rig's) or the
    law; zero torque at once with the reason, and the next good sample steps on from the last
    good state, with the torque the same steps give when the bad message never came."""
    def run(bad):
        sup, clock, _ = make(law=law)
        taus = []
        for k in range(3):
            clock.t = 100.0 + k * 1e-3
            sample(sup, clock, clock.t)
            taus.append(sup.tick(clock.t).out.tau[0])
        before = _law_state(sup)
        if bad:
            reason = sup.store(names, positions, velocities, ns)
            assert reason is not None and why in reason, reason
            assert _law_state(sup) == before
            result = sup.refuse_input(reason)
            assert result.zero and result.refused and why in sup.status
            assert sup.tick(clock.t + 5e-4) == (None, False, False)  # nothing fresh to step on
        clock.t = 100.003
        sample(sup, clock, clock.t)
        resumed = sup.tick(clock.t)
        assert resumed.out is not None and sup.status == 'running'
        return taus + [resumed.out.tau[0]], sup.refused_inputs
    clean, none_refused = run(False)
    taus, refused = run(True)
    assert none_refused == 0 and refused == 1
    assert taus == clean


def test_stamps_that_run_backwards_never_step_the_law():
    """Issue #25's probe: shoulder samples stamped 1e6 - k x 5 ms. Once the first is taken every
    later one is refused, whatever the one before it was: one law step, not every other."""
    sup, clock, steady = make()
    steps = refusals = zeros = 0
    for k in range(300):
        clock.t = steady.t = 100.0 + k * 5e-3
        stamp_ns = int(round((1e6 - k * 5e-3) * 1e9))
        results = []
        for name, q in (('shoulder', Q[0]), ('elbow', Q[1])):
            reason = sup.store([name], [q], [0.0], stamp_ns)
            if reason is not None:
                refusals += 1
                results.append(sup.refuse_input(reason))
        results.append(sup.tick(clock.t))
        steps += sum(r.out is not None for r in results)
        zeros += sum(r.zero for r in results)
    assert steps == 1 and refusals == 2 * 299
    # The zero is repeated at the hold interval (20 ms, on this 5 ms grid every 4th or 5th
    # sample) over the 1.495 s, not once per bad message (598).
    assert 1.495 / 0.025 <= zeros <= 1.495 / 0.02 + 1


def test_a_repeated_stamp_is_refused_at_the_door_and_the_samples_go_stale():
    sup, clock, _ = make()
    sample(sup, clock, 100.0)
    assert sup.tick(100.0).out is not None
    zeros = []
    for k in range(1, 60):                        # fresh arrivals, frozen stamp, for 59 ms
        clock.t = 100.0 + k * 1e-3
        assert 'not newer' in sup.store(['shoulder'], [Q[0]], [0.0], 100_000_000_000)
        result = sup.tick(clock.t)
        assert result.out is None
        if result.zero:
            zeros.append(clock.t)
    assert 'shoulder measurement is stale' in sup.status
    assert zeros and zeros[0] == pytest.approx(100.0 + STALE + 1e-3)


def test_enabling_again_takes_a_source_whose_clock_restarted():
    sup, clock, _ = make()
    sample(sup, clock, 100.0)
    assert sup.tick(100.0).out is not None
    clock.t = 100.001
    assert sup.store(['shoulder'], [Q[0]], [0.0], 1_000_000) is not None
    sup.enable(False)
    sup.enable(True)
    sample(sup, clock, 0.001)
    assert sup.tick(100.001).out is not None


def test_disabled_holds_and_enabling_starts_a_fresh_step_and_reference():
    sup, clock, _ = make()
    sample(sup, clock, 100.0)
    sup.tick(100.0)
    sup.enable(False)
    assert sup.tick(100.0).zero and sup.status.startswith('disabled')
    sup.enable(True)
    assert not sup.reference.started
    clock.t = 100.001
    sample(sup, clock, 100.001)
    assert sup.tick(100.001).out is not None and sup.reference.started


def test_the_watchdog_holds_when_samples_and_ticks_stop_but_only_says_so_in_lockstep():
    sup, clock, steady = make()
    assert sup.watchdog(0.5) is None
    steady.t += 0.6
    result = sup.watchdog(0.5)
    assert result.zero and 'no measurement for 0.60 s' in sup.status
    lock, _, lsteady = make(lockstep=True)
    lsteady.t += 0.6
    quiet = lock.watchdog(0.5)
    assert not quiet.zero and 'lockstep' in lock.status


def test_setpoints_hold_where_the_arm_is_then_move_to_each_target():
    sup, clock, _ = make(trajectory=None)
    ref = sup.reference
    assert ref.set_target(0.3, 100.0, 10.0) is None          # before any measurement
    sample(sup, clock, 100.0)
    sup.tick(100.0)
    y0 = float(forward_kinematics(ARM, Q)[1])
    # The early target is where the reference goes, from the measured y, as eq. (29).
    assert ref.at(100.0)[0][0] == pytest.approx(y0)
    assert ref.at(110.0)[0][0] == pytest.approx(0.3)
    line = ref.set_target(-0.2, 110.0, 10.0)
    assert 'setpoint y = -0.2 m' in line and ref.at(120.0)[0][0] == pytest.approx(-0.2)
    for bad in (math.nan, 1.0, -2.0):
        with pytest.raises(ValueError, match='reach'):
            ref.set_target(bad, 120.0, 10.0)


def test_joint_names_must_be_distinct():
    sup, clock, _ = make()
    with pytest.raises(ValueError, match='distinct'):
        Supervisor(sup.sampled, sup.reference, ('a', 'a'), clock, clock, STALE, 10.0)


def test_timing_figures_are_the_percentiles_of_what_was_recorded():
    stats = TimingStats(window=100)
    for k in range(101):
        stats.tick(k * 1e-3)
        stats.latency(2e-4 + k * 1e-6, 1e-3, 1e-4)
    figures = stats.summary(1000.0)
    assert figures['rate_hz'] == pytest.approx(1000.0)
    # The window keeps the last 100: latencies of 0.201 to 0.300 ms, median 0.2505 ms.
    assert figures['shoulder_latency_p50_ms'] == pytest.approx(0.2505, abs=1e-9)
    assert figures['shoulder_arrival_latency_p99_ms'] == pytest.approx(0.1)


# --- the lockstep tick (LockstepTicks) ------------------------------------------------------

def test_a_lockstep_tick_waits_for_the_samples_it_announces_and_is_answered_once():
    ticks = LockstepTicks()
    assert ticks.offer([7, 2_000_000, 1_000_000, 0]) is None
    assert ticks.due(999_999, 0) is None             # the shoulder sample still in flight
    assert ticks.due(1_000_000, 0) == (7, 2_000_000, 1_000_000)
    assert ticks.due(1_000_000, 0) is None and ticks.pending is None     # answered once
    assert 'need [tick, time, shoulder stamp, elbow stamp]' in ticks.offer([1, 2, 3])
    assert ticks.pending is None                     # a malformed tick is not kept


def test_the_mirrored_soft_limits_zero_a_law_torque_pushing_the_shoulder_out():
    """The controller mirrors the drive's limits: at the upper limit (q1 = -0.68 rad here) the
    law's first torque for case 2 (positive: it turns the shoulder further up) goes out as zero
    and the status says so; inside the limits it passes unchanged."""
    free, clock, _ = make()
    sample(free, clock, 100.0)
    tau = free.tick(100.0).out.tau[0]
    assert tau > 0.0
    sup, clock, _ = make(limits=JointLimits(-3.0, -0.68, 10.0))
    sample(sup, clock, 100.0)
    limited = sup.tick(100.0)
    assert limited.out.tau[0] == 0.0 and not limited.zero
    assert sup.status.startswith('soft limit: zero torque: position -0.680 rad, at the upper')
    wide, clock, _ = make(limits=JointLimits(-3.0, 3.0, 10.0))
    sample(wide, clock, 100.0)
    assert wide.tick(100.0).out.tau[0] == tau and wide.status == 'running'


def test_a_torque_the_soft_limit_zeroes_winds_up_neither_the_integral_nor_the_observer():
    """Anti-windup at the mirrored limits: held at the upper limit while case 2 asks to go up,
    the law's torque is zeroed step after step; its integral and tau^ memory stay where they
    were (as at a singular Ja~) instead of growing against the limit, and the observer of
    fmtej_rig is told the zero that went out, not the law's torque."""
    def rig_supervisor(limits):
        clock, steady = ManualClock(100.0), ManualClock(5.0)
        law = TaskSpaceController(ARM, law_config('fmtej_rig', dt=0.001))
        sampled = SampledController(law, 0.001)
        ref = ReferenceSource(PAPER_TRAJECTORIES['case2'](), ARM)
        return Supervisor(sampled, ref, ('shoulder', 'elbow'), clock, steady, STALE, 10.0,
                          limits=limits), clock, law, sampled
    runs = {}
    for label, limits in (('free', None), ('limited', JointLimits(-3.0, -0.68, 10.0))):
        sup, clock, law, sampled = rig_supervisor(limits)
        for k in range(200):
            clock.t = 100.0 + 0.001 * k
            sample(sup, clock, clock.t)
            out = sup.tick(clock.t).out
        # The command the observer's model has acting from now on.
        runs[label] = (law.accumulators(), out.tau[0],
                       sampled.observer._command_at(clock.t + 1.0)[0])
    (integral, tau_prev, _), tau, _ = runs['free']
    assert integral[0] > 0.0 and tau > 0.0            # free, the law winds up towards +y
    assert runs['free'][2] == [tau]
    (integral, tau_prev, memory), tau, acting = runs['limited']
    assert tau == 0.0
    assert integral == [0.0] and tau_prev == [0.0] and memory == [0.0]
    assert acting == [0.0]


def test_law_steps_that_repeatedly_come_later_than_the_stale_timeout_hold_until_back():
    """Issue #24: one gap over the stale timeout is the stale rule's; three within 2 s are a
    loop that cannot keep up: every tick holds (zero torque, the figures in the status),
    'warn' then 'error' after 2 s, and the law steps again once the last second has held no
    long gap for a second."""
    sup, clock, steady = make(pace=law_step_pace(STALE, 1000.0))

    def run(until, period):
        """Sample and tick every ``period`` s until ``until``; [(t, law stepped, zero)]."""
        out = []
        while clock.t < until - 1e-9:
            clock.t += period
            steady.t += period
            sample(sup, clock, clock.t)
            result = sup.tick(clock.t)
            out.append((clock.t, result.out is not None, result.zero))
        return out

    clock.t -= 0.01
    steady_run = run(102.0, 0.01)
    assert all(stepped for _, stepped, _ in steady_run)          # 100 Hz: every sample steps
    assert sup.pace_level == 'ok'
    late = run(105.0, 0.08)              # every law step 80 ms after the last: over 50 ms
    # A step over one long gap is refused (its dt: the stale rule), the next is a first step;
    # at the third long gap within 2 s the loop is behind and no sample steps the law.
    stepped = [t for t, s, _ in late if s]
    assert stepped and max(stepped) < 102.24 + 1e-6, stepped
    assert re.search(r'falling behind: \d+ gaps over 0.05 s', sup.status), sup.status
    assert sup.pace_level == 'error' and sup.last_tau is None    # behind for over 2 s
    assert any(zero for _, _, zero in late)
    back = run(108.0, 0.01)
    resumed = [t for t, s, _ in back if s]
    assert resumed and 2.0 <= resumed[0] - 105.0 < 2.05, resumed[:1]
    assert all(s for t, s, _ in back if t >= resumed[0]) and sup.pace_level == 'ok'
    assert sup.status == 'running'


def test_the_stamp_rule_takes_zero_only_on_a_sim_clock():
    assert stamp_problem(0, None, zero_valid=True) == ''
    assert 'unset stamp' in stamp_problem(0, None)
    assert 'unset stamp' in stamp_problem(-5, None, zero_valid=True)
    assert 'not newer' in stamp_problem(7, 7) and stamp_problem(8, 7) == ''


@pytest.mark.parametrize('law', ['fmtej', 'fmtej_rig'])
@pytest.mark.parametrize('stop', ['estop', 'inactive', 'fault', 'behind', 'a new word'])
def test_a_stop_of_the_drive_holds_and_the_first_command_after_it_is_a_fresh_starts(stop, law):
    """Issue #25: while the drive says its output is stopped every tick holds (zero torque, no
    law step: the integral and the memory do not grow against an arm the motor does not move);
    once it is back, the first command is exactly the one a freshly started controller gives
    on the same sample."""
    sup, clock, _ = make(law=law)
    for k in range(50):
        clock.t = 100.0 + k * 1e-3
        sample(sup, clock, clock.t, q=(Q[0] + 1e-4 * k, Q[1]))
        assert sup.tick(clock.t).out is not None
    accumulators = sup.sampled.controller.accumulators()
    assert sup.drive_output(stop, 'why').zero and stop in sup.status
    for k in range(50, 80):
        clock.t = 100.0 + k * 1e-3
        sample(sup, clock, clock.t, q=(Q[0] - 0.01 * (k - 50), Q[1]))
        result = sup.tick(clock.t)
        assert result.out is None and 'the drive output is stopped' in sup.status
    assert sup.sampled.controller.accumulators() == accumulators
    assert sup.drive_output('', 'back') == (None, False, False)
    q = (Q[0] - 0.3, Q[1] + 0.1)
    clock.t = 100.08
    sample(sup, clock, clock.t, q=q)
    resumed = sup.tick(clock.t).out
    fresh, fclock, _ = make(law=law)
    fclock.t = clock.t
    sample(fresh, fclock, clock.t, q=q)
    first = fresh.tick(clock.t).out
    assert resumed.tau == first.tau and resumed.internals == first.internals


@pytest.mark.parametrize('stop', ['soft_limit', 'stall'])
def test_a_soft_limit_or_a_stall_of_the_drive_is_not_a_stop(stop):
    sup, clock, _ = make()
    assert sup.drive_output(stop, 'why') == (None, False, False)
    sample(sup, clock, 100.0)
    assert sup.tick(100.0).out is not None and sup.output_stop is None
