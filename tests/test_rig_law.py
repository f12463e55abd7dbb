"""The fuzzy MTEJ through the rig's loop (issue #12): the loop options of LawConfig one by one,
the observer, and fmtej_rig against the issue's bounds on the offline runner.

The closed-loop figures are pinned on seed 0 (the scenarios' default); docs/control-laws.md
gives them over 16 seeds (`fmtej-study-loop --ablation`) and the delay margins.
"""

import math

import numpy as np
import pytest

from fmtej_controller.arm import PlanarArm, task_position
from fmtej_controller.effective import (effective_inertia, effective_jacobian,
                                        task_space_inertia_lists)
from fmtej_controller.laws import (continuous_memory, ControlConfigError, law_config,
                                   LawConfig, sampled_damping_gain, TaskSpaceController)
from fmtej_controller.observer import ObserverConfig, ObserverConfigError, StateObserver
from fmtej_sim.experiment import simulate
from fmtej_sim.loop import SensorLoop
from fmtej_sim.plant import Plant, PlantParams
from fmtej_sim.presets import build_plant, preset_dict
from fmtej_sim.scenario import apply_override, load_scenario, parse

RIG = build_plant(preset_dict('rig'))
REST = [-0.68, 1.57]


# --- the equations of the options -------------------------------------------------------------

def test_task_space_inertia_is_eq_8_and_moves_the_task_as_the_model_does():
    arm = RIG.arm
    for q in ([-0.68, 1.57], [0.1, 1.2], [-0.3, 2.0]):
        ja = effective_jacobian(arm, np.array(q)).tolist()
        haa = effective_inertia(arm, np.array(q)).tolist()
        h_task = task_space_inertia_lists(ja, haa)[0][0]
        # A task force f through eq. (6) gives tau = Ja~ f; the passive joint free, the active
        # joint accelerates by tau / Haa~, the task by Ja~ qa'' (at rest): f / H^.
        f = 0.7
        qa_dd = ja[0][0] * f / haa[0][0]
        assert ja[0][0] * qa_dd == pytest.approx(f / h_task, rel=1e-12)
        assert 0.2 < h_task < 0.6                         # kg, the rig arm (docs)
        # Table 4's kD held over the drive's 10 ms step is near the limit (2) of a sampled
        # mass: docs/control-laws.md, 'Through the rig's loop', cause 1.
        assert 70.0 * 0.01 / h_task > 1.75


def test_sampled_damping_gain_slows_a_held_mass_exactly_as_the_continuous_damper():
    inertia, kd = 0.35, 70.0
    for dt in (1e-4, 1e-3, 1e-2, 5e-2):
        c = sampled_damping_gain(kd, inertia, dt)
        v0 = 0.01
        v1 = v0 - c * v0 * dt / inertia                  # the force c v0, held over dt
        assert v1 == pytest.approx(v0 * math.exp(-kd * dt / inertia), rel=1e-9)
        assert c <= min(kd, inertia / dt) + 1e-12
    assert sampled_damping_gain(kd, inertia, 1e-7) == pytest.approx(kd, rel=1e-4)


def test_continuous_memory_is_exact_over_any_split_and_eq_9_is_its_euler_step():
    p, kt, T = 0.3, 0.8, 0.01
    one = continuous_memory(0.1, p, kt, 0.02, T)
    two = continuous_memory(continuous_memory(0.1, p, kt, 0.01, T), p, kt, 0.01, T)
    assert one == pytest.approx(two, rel=1e-12)                     # a semigroup in dt
    far = continuous_memory(0.1, p, kt, 100.0, T)
    assert far == pytest.approx(kt * p / (1 - kt), rel=1e-12)      # the fixed point of eq. 9
    assert continuous_memory(0.1, p, 1.0, 0.002, T) == pytest.approx(0.1 + p * 0.2)
    # One Euler step of T M' = kt (P + M) - M with T = dt is eq. (9): M = kt (P + M_prev).
    small = 1e-6
    euler = 0.1 + (kt * (p + 0.1) - 0.1) * small / T
    assert continuous_memory(0.1, p, kt, small, T) == pytest.approx(euler, rel=1e-6)


def rig_controller(**changes):
    return TaskSpaceController(RIG.arm, law_config('fmtej_rig', **changes))


def step(controller, e=0.0, de=0.0, dt=0.01):
    """One step with the end-effector at rest and the reference e away in y."""
    y = float(task_position(controller.arm, np.array(REST))[0])
    return controller.compute(REST, [0.0, 0.0], ([y + e], [de], [0.0]), dt=dt)


def test_integral_of_the_gained_error_cannot_jump_when_the_fuzzy_gain_does():
    for form, jumps in (('gain_times_integral', True), ('integral_of_gained_error', False)):
        c = rig_controller(integral_form=form, rest_error_m=0.0, observer=None)
        for _ in range(50):
            out = step(c, e=0.002)                    # a standing error: D1 opens, kI~ high
        before = out.internals['integral_cmd'][0]
        out = step(c, e=0.002, de=0.05)               # a rate burst: D1 closes, kI~ drops
        change = abs(out.internals['integral_cmd'][0] - before)
        kI = out.internals['kI_eff'][0]
        assert kI < 0.4 * 350.0                      # the gain did drop
        if jumps:
            assert change > 0.3 * abs(before)
        else:
            assert change <= kI * 0.002 * 0.01 + 1e-12   # one step's increment at most


def test_rest_band_holds_then_leaks_the_integral_and_memory_with_hysteresis():
    c = rig_controller(observer=None)
    cfg = c.config
    for _ in range(100):
        out = step(c, e=0.001)                       # outside the band: they build up
    built = out.internals['integral'][0], out.internals['tau_hat'][0]
    assert built[0] > 0 and built[1] > cfg.kp * 0.001
    for k in range(100):                             # 1 s inside the band
        out = step(c, e=0.5 * cfg.rest_error_m)
    integral = out.internals['integral'][0]
    assert integral == pytest.approx(built[0] * math.exp(-1.0 / cfg.rest_leak_s), rel=0.05)
    # Inside the widened band (between 1x and the hysteresis) it stays at rest ...
    out = step(c, e=1.5 * cfg.rest_error_m)
    held = out.internals['integral'][0]
    assert held == pytest.approx(integral * math.exp(-0.01 / cfg.rest_leak_s), rel=1e-9)
    # ... and beyond it integrates again: kI~ e dt added.
    out = step(c, e=3.0 * cfg.rest_error_m)
    added = out.internals['kI_eff'][0] * 3.0 * cfg.rest_error_m * 0.01
    assert out.internals['integral'][0] == pytest.approx(held + added, rel=1e-9)


def test_memory_gain_limit_bounds_kt():
    c = rig_controller(observer=None, rest_error_m=0.0)
    out = step(c, e=1e-6)
    assert out.internals['kt'][0] == pytest.approx(0.8)
    literal = TaskSpaceController(RIG.arm, law_config('fmtej'))
    assert step(literal, e=1e-6).internals['kt'][0] > 0.99


@pytest.mark.parametrize('field, value', [
    ('rate_discretisation', 'euler'), ('integral_form', 'both'), ('memory_time_s', -1.0),
    ('memory_gain_limit', 1.5), ('rest_error_m', math.nan), ('rest_hysteresis', 0.5),
    ('rest_leak_s', -0.1), ('observer', {'horizon_s': 0.001})])
def test_bad_loop_options_are_refused_with_their_name(field, value):
    with pytest.raises(ControlConfigError, match=field):
        LawConfig(**{field: value})
    with pytest.raises(ControlConfigError, match='rest_rate_mps'):
        LawConfig(rest_error_m=0.001, rest_rate_mps=0.0)


@pytest.mark.parametrize('field', ['horizon_s', 'active_rate_tau_s', 'passive_position_tau_s'])
def test_bad_observer_settings_are_refused_with_their_name(field):
    with pytest.raises(ObserverConfigError, match=field):
        ObserverConfig(**{field: -0.01})


# --- the observer -----------------------------------------------------------------------------

def observe_loop(params, torque, duration, config, seed=0):
    """Run a plant through its loop under an open-loop torque, feed the observer; return the
    prediction errors (estimate - truth at the instant predicted) and the raw sample errors."""
    plant = Plant(params, REST, [0.0, 0.0], seed=seed)
    loop = SensorLoop(plant, seed=seed)
    observer = StateObserver(params.arm, config)
    newest = {}
    predicted, raw = [], []
    dt = 1e-3
    pending = {}
    for k in range(int(round(duration / dt))):
        t = k * dt
        for s in loop.deliveries():
            observer.sample(s.joints, s.q, s.qd, s.stamp)
            for j, qj in zip(s.joints, s.q):
                newest[j] = qj
        if pending.get(k) is not None:                   # the truth at the predicted instant
            est, sample = pending.pop(k)
            predicted.append([est[0] - plant.q[0], est[1] - plant.q[1]])
            raw.append([sample[0] - plant.q[0], sample[1] - plant.q[1]])
        u = torque(t)
        estimate = observer.estimate(t)
        horizon_steps = int(round(config.horizon_s / dt))
        if estimate is not None and len(newest) == 2 and k > 100:
            pending[k + horizon_steps] = (estimate[0], [newest[0], newest[1]])
        observer.command([u], t)
        loop.command([u], t)
        loop.advance(dt)
    return np.array(predicted), np.array(raw)


def test_observer_predicts_the_arm_through_the_rig_loop_far_better_than_its_samples():
    params = RIG.with_changes(coulomb=(0.0, 0.0), static=(0.0, 0.0),
                              actuation_delay_s=0.002, actuation_jitter_s=0.0)

    def torque(t):
        return 0.15 * math.sin(2 * math.pi * 1.0 * t)

    pred, raw = observe_loop(params, torque, 3.0, ObserverConfig(horizon_s=0.002))
    rms_pred, rms_raw = np.sqrt(np.mean(pred ** 2, axis=0)), np.sqrt(np.mean(raw ** 2, axis=0))
    # The elbow is seen 35 ms late at 60 fps: the newest sample is tens of mrad off the arm
    # at the command's instant, the prediction within a few.
    assert rms_raw[1] > 0.01
    assert rms_pred[1] < rms_raw[1] / 5
    assert rms_pred[0] < rms_raw[0]


def test_observer_disturbance_takes_up_an_unknown_friction_torque():
    one = PlanarArm(lengths=(0.4,), com=(0.2,), masses=(0.25,), inertias=(0.0034,),
                    active=(0,), task=('y',))
    params = PlantParams(one, viscous=0.02, shoulder_rate_hz=100.0)
    plant = Plant(params, [0.0], [0.0])
    loop = SensorLoop(plant)
    observer = StateObserver(one, ObserverConfig())
    for k in range(3000):                              # 3 s under 0.1 N m
        for s in loop.deliveries():
            observer.sample(s.joints, s.q, s.qd, s.stamp)
        observer.command([0.1], k * 1e-3)
        loop.command([0.1])
        loop.advance(1e-3)
    # The model has no viscous friction: the disturbance is -b q' (the arm at its speed).
    assert observer.disturbance[0] == pytest.approx(-0.02 * plant.qd[0], rel=0.05)


# --- fmtej_rig through the loop: the bounds -----------------------------------------

def run(controller, loop, scenario='case2', plant=None):
    s = load_scenario(scenario)
    if plant:
        apply_override(s, f'plant={plant}')
    apply_override(s, f'plant.loop={loop}')
    return simulate(parse(s), controller)[1]


@pytest.fixture(scope='module')
def case2():
    return {(c, loop): run(c, loop) for c in ('fmtej', 'fmtej_rig')
            for loop in ('rig', 'ideal', 'rig_slow')}


def test_the_literal_fuzzy_mtej_chatters_through_the_rig_loop(case2):
    m = case2['fmtej', 'rig']
    assert m['torque_std_nm'] > 0.3 and m['torque_at_limit_fraction'] > 0.3
    assert m['control_energy_n2m2s'] > 10 * case2['fmtej', 'ideal']['control_energy_n2m2s']


def test_fmtej_rig_is_quiet_and_accurate_through_the_rig_loop(case2):
    m, ideal = case2['fmtej_rig', 'rig'], case2['fmtej_rig', 'ideal']
    assert m['torque_window_start_s'] == 10.0
    assert m['steady_state_error_m'] <= 0.3e-3                    # issue: <= 0.3 mm
    assert m['torque_std_nm'] <= 0.03                             # <= 0.03 N m after 10 s
    assert m['time_at_limit_after_transient_s'] == 0.0
    assert m['control_energy_n2m2s'] <= 1.5 * ideal['control_energy_n2m2s']
    assert m['min_abs_ja_eff_m'] > 0.2                            # the task was kept
    assert m['overshoot_percent'] < 15.0


def test_fmtej_rig_holds_through_a_30_fps_50_ms_camera(case2):
    m = case2['fmtej_rig', 'rig_slow']
    assert m['torque_std_nm'] <= 0.05 and m['steady_state_error_m'] <= 0.5e-3


def test_fmtej_rig_tracks_case_1_through_the_loop_within_1_5_times_its_ideal_rms():
    rig, ideal = run('fmtej_rig', 'rig', 'case1'), run('fmtej_rig', 'ideal', 'case1')
    assert rig['rms_error_m'] <= 1.5 * ideal['rms_error_m']
    assert rig['rms_error_m'] < run('fmtej', 'ideal', 'case1')['rms_error_m']
    assert rig['torque_at_limit_fraction'] == 0.0


def test_observer_does_not_predict_across_a_jump_of_the_stamps():
    observer = StateObserver(RIG.arm, ObserverConfig())
    observer.sample((0,), [-0.68], [0.0], 1.0)
    observer.sample((1,), [1.57], [0.0], 1.0)
    assert observer.estimate(1.01) is not None
    # A shoulder sample stamped 1000 s later: no 1000 s of model integration, a fresh start
    # (the elbow is not known at that time yet), and no estimate across the gap meanwhile.
    observer.sample((0,), [-0.6], [0.0], 1001.0)
    assert observer.estimate(1001.0) is None
    observer.sample((1,), [1.5], [0.0], 1001.0)
    q, _ = observer.estimate(1001.0)
    assert q == pytest.approx([-0.6, 1.5])
    assert observer.estimate(5000.0) is None
