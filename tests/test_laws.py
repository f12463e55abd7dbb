"""Control laws against the simulated plant: accuracy, the paper's equations, safe behaviour."""

import math

import numpy as np
import pytest

from fmtej_controller.arm import PlanarArm, task_position, uniform_arm
from fmtej_controller.effective import effective_jacobian
from fmtej_controller.laws import (ControlConfigError, fuzzy_tuned_gains, law_config,
                                   LAW_NAMES, low_pass_coefficient, make_controller,
                                   MeasurementError, soft_switch_gain, task_force,
                                   TaskSpaceController, transpose_torque)
from fmtej_controller.metrics import compute_metrics
from fmtej_controller.trajectories import (case1, case2, Constant, ExponentialStep,
                                           TaskTrajectory)
from fmtej_sim.experiment import run_closed_loop
from fmtej_sim.presets import build_plant, preset_dict

PAPER_Q0 = [-0.68, 1.57]


def table5(**changes):
    fields = preset_dict('table5')
    fields.update(changes)
    return build_plant(fields)


def run(params, name, trajectory, duration, q0=PAPER_Q0, **overrides):
    overrides.setdefault('torque_limit', min(params.torque_limit))
    controller = make_controller(params.arm, name, **overrides)
    cols, _ = run_closed_loop(params, controller, trajectory, q0, [0.0] * params.arm.n,
                              controller.config.dt, duration)
    return cols


def metrics(cols, trajectory, coordinate='y', **options):
    return compute_metrics(cols['t'], cols['e'], cols['tau_applied'], y=cols[coordinate],
                           step_initial=trajectory.initial_value()[0],
                           step_final=trajectory.final_value()[0], **options)


# --- the paper's equations --------------------------------------------------------------------

def test_soft_switch_is_one_at_zero_error_and_decays_with_error_and_rate():
    assert soft_switch_gain(0.0, 0.0, 0.003, 0.03) == 1.0
    assert soft_switch_gain(0.003, 0.0, 0.003, 0.03) == pytest.approx(math.exp(-1))
    assert soft_switch_gain(-0.003, 0.03, 0.003, 0.03) == pytest.approx(math.exp(-2))
    # The paper's literal "3 m": kt stays ~1 for any realistic error (the notes' warning).
    assert soft_switch_gain(0.01, 0.05, 3.0, 30.0) > 0.99


def test_fuzzy_gains_span_the_ranges_of_eq_13():
    assert fuzzy_tuned_gains(-0.5, -0.6, 350.0, 70.0) == pytest.approx((0.0, 28.0))
    assert fuzzy_tuned_gains(0.5, 0.6, 350.0, 70.0) == pytest.approx((350.0, 112.0))


def test_task_force_sums_the_terms_of_eq_12():
    assert task_force(0.01, -0.02, 0.5, 2.0, 40.0, 70.0, 350.0, 0.25) == pytest.approx(
        40 * 0.01 - 70 * 0.02 + 350 * 0.5 + 0.25 * 2.0)


def test_transpose_torque_is_eq_6_for_a_square_jacobian():
    ja = [[0.3, -0.1], [0.2, 0.4]]
    f = [1.5, -2.0]
    np.testing.assert_allclose(transpose_torque(ja, f), np.array(ja).T @ np.array(f))


def test_low_pass_reaches_63_percent_after_one_time_constant():
    fc, dt = 10.0, 1e-4
    alpha = low_pass_coefficient(fc, dt)
    y = 0.0
    for _ in range(int(round(1.0 / (2 * math.pi * fc) / dt))):
        y += alpha * (1.0 - y)
    assert y == pytest.approx(1 - math.exp(-1), abs=2e-3)
    assert low_pass_coefficient(0.0, dt) == 1.0


# --- configuration and bad input --------------------------------------------------------------

@pytest.mark.parametrize('changes, word', [
    (dict(law='pid'), 'unknown law'), (dict(kp=-1.0), 'kp'), (dict(e_max=0.0), 'e_max'),
    (dict(kd=math.nan), 'kd'), (dict(torque_limit=0.0), 'torque_limit'),
    (dict(memory_source='before'), 'memory_source'), (dict(jacobian='numeric'), 'jacobian'),
    (dict(filter_cutoff_hz=600.0, dt=0.001), 'Nyquist'),
])
def test_bad_configuration_is_rejected_with_its_reason(changes, word):
    with pytest.raises(ControlConfigError, match=word):
        law_config('fmtej', **changes)


def test_transpose_law_needs_as_many_task_coordinates_as_actuators():
    arm = PlanarArm(lengths=(0.5, 0.5), com=(0.25, 0.25), masses=(0.5, 0.5),
                    inertias=(0.01, 0.01), active=(0,), task=('x', 'y'))
    with pytest.raises(ControlConfigError, match='m = a'):
        TaskSpaceController(arm)


@pytest.mark.parametrize('q, qd', [([0.1], [0.0, 0.0]), ([0.1, math.nan], [0.0, 0.0]),
                                   ([0.1, 0.2], [math.inf, 0.0])])
def test_bad_measurements_raise_instead_of_commanding(q, qd):
    ctrl = make_controller(table5().arm, 'fmtej')
    with pytest.raises(MeasurementError):
        ctrl.compute(q, qd, ((0.1,), (0.0,), (0.0,)))


def test_degenerate_effective_jacobian_freezes_integral_and_memory():
    params = table5()
    arm = params.arm
    # Find a configuration with Ja~ = 0 along q1 at fixed q2 (the null-motion singularity).
    q2 = 2.6
    q1s = np.linspace(-math.pi, math.pi, 20001)
    ja = effective_jacobian(arm, np.stack([q1s, np.full_like(q1s, q2)], axis=1))[:, 0, 0]
    q1 = q1s[np.argmin(np.abs(ja))]
    ctrl = make_controller(arm, 'fmtej', ja_min=0.01)
    ref = ((0.5,), (0.0,), (0.0,))    # far away: integral and memory would wind up
    outs = [ctrl.compute([q1, q2], [0.0, 0.0], ref) for _ in range(500)]
    assert all(out.degenerate for out in outs)
    assert 'cannot be moved' in outs[-1].status
    assert outs[-1].internals['integral'][0] == 0.0
    assert abs(outs[-1].internals['ja_eff'][0]) < 0.01
    assert max(abs(out.tau[0]) for out in outs) <= ctrl.config.torque_limit
    # Leaving the singularity, the accumulators run again.
    out = ctrl.compute([q1 + 0.5, q2], [0.0, 0.0], ref)
    assert not out.degenerate and out.internals['integral'][0] > 0.0


# --- accuracy against the plant ----------------------------------------------------------------

def test_open_loop_commands_nothing_and_the_arm_stays_at_rest():
    params = table5()
    cols = run(params, 'open_loop', case2(), 1.0)
    assert np.all(cols['tau_cmd'] == 0.0)
    np.testing.assert_allclose(cols['q1'], PAPER_Q0[0], atol=1e-12)
    np.testing.assert_allclose(cols['q2'], PAPER_Q0[1], atol=1e-12)


@pytest.mark.parametrize('name', ['tej', 'mtej', 'mtej_i100', 'fmtej'])
def test_every_law_brings_the_frictionless_arm_to_the_point_to_point_target(name):
    params = table5(coulomb=[0.0, 0.0], static=[0.0, 0.0])
    traj = case2()
    cols = run(params, name, traj, 15.0)
    m = metrics(cols, traj)
    # Measured (15 s): tej 0.03 mm, mtej 0.07 mm, mtej_i100 1.1 mm, fmtej 0.13 mm.
    assert m['steady_state_error_m'] < 3e-3
    assert m['final_abs_error_m'] < 3e-3
    assert np.all(np.abs(cols['tau_applied']) <= 0.5 + 1e-12)


def test_pd_transpose_law_tracks_case1_on_the_frictionless_arm():
    params = table5(coulomb=[0.0, 0.0], static=[0.0, 0.0])
    traj = case1()
    cols = run(params, 'tej', traj, 20.0)
    m = metrics(cols, traj, transient_s=8.0)
    # Table-4 gains are heavily overdamped here (slow pole kP/kD ~ 0.6 rad/s): the tracking
    # lag is a few mm on a 0.1 m sine; measured RMS 2.1 mm, max 7.2 mm after 8 s.
    assert m['rms_error_m'] < 4e-3
    assert m['max_abs_error_after_transient_m'] < 12e-3


def test_coulomb_friction_leaves_a_pd_law_short_of_the_target():
    traj = case2()
    smooth = metrics(run(table5(coulomb=[0.0, 0.0], static=[0.0, 0.0]), 'tej', traj, 10.0),
                     traj)
    rough = metrics(run(table5(), 'tej', traj, 10.0), traj)
    # TEJ has no integral action, so 0.1 N m of shoulder friction costs millimetres
    # (measured 4.4 mm against 0.48 mm without friction, 10 s).
    assert rough['steady_state_error_m'] > 2e-3
    assert rough['steady_state_error_m'] > 4 * smooth['steady_state_error_m']


def test_torque_saturation_and_filter_bound_the_command():
    params = table5(torque_limit=[0.2])
    cols = run(params, 'mtej_i250', case2(), 3.0, torque_limit=0.2)
    assert np.max(np.abs(cols['tau_cmd'])) <= 0.2 + 1e-12
    assert np.max(np.abs(cols['tau_cmd'])) > 0.19    # the limit is really reached


def test_memory_before_or_after_saturation_agree_when_nothing_saturates_or_filters():
    params = table5(coulomb=[0.0, 0.0], static=[0.0, 0.0])
    traj = TaskTrajectory((ExponentialStep(final=0.08, rate=2.0, initial=0.0),))
    common = dict(filter_cutoff_hz=0.0, torque_limit=100.0)
    raw = run(params, 'mtej', traj, 2.0, memory_source='raw', **common)
    applied = run(params, 'mtej', traj, 2.0, memory_source='applied', **common)
    np.testing.assert_allclose(raw['e'], applied['e'], atol=1e-9)


def test_mass_free_jacobian_runs_the_same_loop_as_the_model_for_uniform_links():
    arm = uniform_arm((0.5, 0.5), (0.5, 0.5))
    fields = preset_dict('table5')
    fields['arm'].update(com=list(arm.com), inertias=list(arm.inertias))
    params = build_plant(fields)
    model = run(params, 'fmtej', case2(), 3.0, jacobian='model')
    free = run(params, 'fmtej', case2(), 3.0, jacobian='mass_free')
    # The two Jacobians agree to rounding; stick-slip events let rounding grow to ~3e-7 m.
    np.testing.assert_allclose(model['e'], free['e'], atol=2e-6)


def test_acceleration_estimate_follows_the_true_error_acceleration():
    # Feed the controller an exactly known motion and compare its e'' with the analytic one.
    arm = table5().arm
    ctrl = make_controller(arm, 'open_loop', dde_cutoff_hz=50.0)
    dt, w = 0.001, 2.0
    out = None
    errors = []
    for k in range(3000):
        t = k * dt
        q = [PAPER_Q0[0] + 0.1 * math.sin(w * t), PAPER_Q0[1]]
        qd = [0.1 * w * math.cos(w * t), 0.0]
        out = ctrl.compute(q, qd, ((0.0,), (0.0,), (0.0,)))
        if t > 0.5:
            # e = -y(q1): e'' = -(d2y/dq1^2 q1'^2 + dy/dq1 q1'')
            th1, th2 = q[0], q[0] + q[1]
            dy = 0.5 * math.cos(th1) + 0.5 * math.cos(th2)
            d2y = -0.5 * math.sin(th1) - 0.5 * math.sin(th2)
            qdd = -0.1 * w * w * math.sin(w * t)
            true = -(d2y * qd[0] ** 2 + dy * qdd)
            errors.append(out.internals['dde'][0] - true)
    # A 50 Hz first-order filter lags a 2 rad/s signal by ~6 ms: error ~1 % of its amplitude.
    assert np.max(np.abs(errors)) < 0.05 * 0.1 * w * w


@pytest.mark.parametrize('active, masses, viscous', [
    ((0, 1), (0.6, 0.4, 0.05), [0.0, 0.0, 0.005]),    # passive distal joint, light last link
    ((0, 2), (0.6, 0.4, 0.2), [0.0, 0.05, 0.0]),      # passive joint in the middle
])
def test_three_link_arm_with_a_passive_joint_reaches_a_planar_setpoint(active, masses, viscous):
    arm_fields = dict(lengths=[0.4, 0.3, 0.25], com=[0.2, 0.15, 0.125], masses=list(masses),
                      inertias=[0.008, 0.003, 0.001], active=list(active), task=['x', 'y'])
    params = build_plant({'arm': arm_fields, 'viscous': viscous, 'torque_limit': [2.0, 2.0]})
    q0 = [0.3, 0.9, 0.6]
    start = task_position(params.arm, np.array(q0))
    goal = start + np.array([-0.03, 0.03])
    traj = TaskTrajectory((Constant(float(goal[0])), Constant(float(goal[1]))))
    controller = make_controller(params.arm, 'tej', torque_limit=2.0)
    cols, _ = run_closed_loop(params, controller, traj, q0, [0.0] * 3, 0.001, 10.0)
    final = np.array([cols['x'][-1], cols['y'][-1]])
    # Measured: 0.14 mm (passive last) and 0.13 mm (passive middle) from the goal at 10 s.
    assert np.linalg.norm(final - goal) < 1e-3
    assert np.all(np.abs(cols['e_x'][5000:]) < np.abs(cols['e_x'][0]) / 3)


def test_three_link_transpose_law_can_lose_the_task_through_the_null_motion():
    # The honest other side: with a heavier passive distal link the uncontrolled passive joint
    # drifts until Ja~ is singular, and the transpose law loses both coordinates (measured:
    # errors well above 0.1 m). The controller must still flag the singularity.
    arm_fields = dict(lengths=[0.4, 0.3, 0.25], com=[0.2, 0.15, 0.125], masses=[0.6, 0.4, 0.2],
                      inertias=[0.008, 0.003, 0.001], active=[0, 1], task=['x', 'y'])
    params = build_plant({'arm': arm_fields, 'viscous': [0.0, 0.0, 0.005],
                          'torque_limit': [2.0, 2.0]})
    q0 = [0.3, 0.9, 0.6]
    goal = task_position(params.arm, np.array(q0)) + np.array([-0.03, 0.03])
    traj = TaskTrajectory((Constant(float(goal[0])), Constant(float(goal[1]))))
    controller = make_controller(params.arm, 'tej', torque_limit=2.0, ja_min=0.002)
    cols, _ = run_closed_loop(params, controller, traj, q0, [0.0] * 3, 0.001, 10.0)
    assert np.max(np.hypot(cols['e_x'], cols['e_y'])) > 0.1
    assert np.sign(cols['ja_eff_x'][0]) != np.sign(cols['ja_eff_x'][-1])   # det crossed 0
    assert cols['degenerate'].any()


def test_all_named_laws_exist_with_the_paper_gains():
    gains = {name: (law_config(name).kp, law_config(name).kd, law_config(name).ki)
             for name in LAW_NAMES if name not in ('open_loop', 'tej', 'mtej')}
    assert gains == {'mtej_i100': (40.0, 70.0, 100.0), 'mtej_i250': (40.0, 70.0, 250.0),
                     'fmtej': (40.0, 70.0, 350.0)}


def test_elapsed_dt_per_step_integrates_over_time_like_a_slower_configured_period():
    """A node that drops timer ticks passes the elapsed time: the integral, e'' and the filter
    must then be those of a controller configured at that period, not of the nominal one."""
    arm = table5().arm
    nominal = make_controller(arm, 'fmtej')                  # configured dt = 1 ms
    slower = make_controller(arm, 'fmtej', dt=0.002)
    ticking = make_controller(arm, 'fmtej')                  # ignores the dropped ticks
    trajectory = case2()
    for k in range(400):
        t = 0.002 * k
        q = [PAPER_Q0[0] + 0.1 * t, PAPER_Q0[1] - 0.05 * t]
        qd = [0.1, -0.05]
        a = nominal.compute(q, qd, trajectory.sample(t), dt=0.002)
        b = slower.compute(q, qd, trajectory.sample(t))
        c = ticking.compute(q, qd, trajectory.sample(t))
    np.testing.assert_allclose(a.tau, b.tau, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.internals['integral'], b.internals['integral'], rtol=1e-12)
    # The states here do not depend on the command, so the integral is sum(e) dt exactly: the
    # controller that assumes the nominal period integrates half the time that passed.
    assert abs(a.internals['integral'][0]) > 1e-4
    assert a.internals['integral'][0] == pytest.approx(2.0 * c.internals['integral'][0])
    with pytest.raises(MeasurementError, match='dt > 0'):
        nominal.compute(q, qd, trajectory.sample(0.0), dt=0.0)
