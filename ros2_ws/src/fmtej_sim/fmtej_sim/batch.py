"""
Many closed loops, compiled: the offline runner compiled with numba, a batch of runs per call.

:func:`fmtej_sim.experiment.run_closed_loop` is the reference: Python floats, the one loop the
nodes share. This module is the same loop, operation for operation, compiled: the plant with its
stick-slip bookkeeping (:class:`fmtej_sim.plant.Plant`), the sampled and delayed sensors and
actuator (:class:`fmtej_sim.loop.SensorLoop`), the controller's sampling rule
(:class:`fmtej_controller.sampling.SampledController`), the state observer
(:class:`fmtej_controller.observer.StateObserver`), the laws
(:class:`fmtej_controller.laws.TaskSpaceController`, every option) and the fuzzy tuner
(:class:`fmtej_controller.fuzzy.FuzzyGainTuner`). The dynamics are the sympy-derived functions
of :mod:`fmtej_controller.derive_dynamics` and the equations are the laws' own functions
(eq. 10, 12, 13, the memory, the filters, the fuzzy sets and centroid, the actuator), the very
code the Python path runs, compiled by numba; the classes' bookkeeping (queues, stick-slip
events, the observer's pending samples) is written out here as scalar code over small arrays.
Every variation (plant parameters, loop timing, controller settings, seed) is a row of
parameters; their random streams are drawn by numpy exactly as the Python path draws them.
:func:`run_tasks` runs a batch of them one after the other in this process (each is its own
event-driven loop); :func:`fmtej_sim.runs.execute` spreads batches over processes or Dask.

It covers what the sweeps and the tuner vary: the 2-link arm with one actuated joint and one
task coordinate (the paper's and the rig's), the transpose laws with ``jacobian: model``. A
task outside that (:func:`unsupported` says why) runs on the Python path, as does a task whose
run stopped the compiled loop (a refused sample, a non-finite state): the Python path then
raises what it raises. The results agree with the Python path's to rounding (the property
test in tests/test_batch.py holds every metric to 1e-9 relative).

The metrics are those of :func:`fmtej_sim.experiment.run_metrics`, computed from the columns
the compiled loop logs (true task coordinate, reference, commanded and applied torque, Ja~,
degenerate flags). Pure code: no ROS.
"""

from collections.abc import Sequence
from functools import lru_cache
import math
import time
from typing import Any

from fmtej_controller import fuzzy as fuzzy_mod, laws, observer
from fmtej_controller.arm import chain_constants, chain_module
from fmtej_controller.fuzzy import centroid_constants, FuzzyGainTuner
from fmtej_controller.laws import LawConfig
from fmtej_controller.sampling import at_stamp_resolution
from fmtej_sim import plant as plant_mod
from fmtej_sim.experiment import run_metrics
import numpy as np

TIME_EPS = 1e-9          # fmtej_sim.loop.TIME_EPS
QUEUE = 4096             # capacity of each delivery queue and command queue of one run
PENDING = 512            # capacity of the observer's pending samples and commands

# Indices of the float parameter row of one variation.
_F = ('visc0 visc1 coul0 coul1 stat0 stat1 deadband plant_limit backlash enc0 enc1 pnoise0 '
      'pnoise1 vnoise0 vnoise1 sh_period sh_latency sh_jitter el_period el_latency el_jitter '
      'act_delay act_jitter q0 q1 qd0 qd1 period kp kd ki fixed_ki e_max de_max limit '
      'alpha_cmd alpha_dde filter_hz dde_hz ja_min cfg_dt mem_time mem_limit rest_e rest_r '
      'rest_hyst rest_leak fz_L fz_L1r fz_L2r fz_L1a fz_L2a '
      'horizon obs_step obs_apos obs_arate obs_dist obs_ppos obs_prate obs_pdamp obs_dlim '
      'obs_gap').split()
# Indices of the integer parameter row.
_I = ('substeps splits sticky steps acts integrates memory fuzzy applied options exact gained '
      'observer row').split()
F = {name: i for i, name in enumerate(_F)}
IX = {name: i for i, name in enumerate(_I)}
# The indices the compiled code reads (numba takes module-level ints as constants).
F_ACT_DELAY = F['act_delay']
F_ALPHA_CMD = F['alpha_cmd']
F_ALPHA_DDE = F['alpha_dde']
F_CFG_DT = F['cfg_dt']
F_DDE_HZ = F['dde_hz']
F_DE_MAX = F['de_max']
F_E_MAX = F['e_max']
F_FILTER_HZ = F['filter_hz']
F_FIXED_KI = F['fixed_ki']
F_FZ = F['fz_L']
F_HORIZON = F['horizon']
F_JA_MIN = F['ja_min']
F_KD = F['kd']
F_KI = F['ki']
F_KP = F['kp']
F_LIMIT = F['limit']
F_MEM_LIMIT = F['mem_limit']
F_MEM_TIME = F['mem_time']
F_OBS_APOS = F['obs_apos']
F_OBS_ARATE = F['obs_arate']
F_OBS_DIST = F['obs_dist']
F_OBS_DLIM = F['obs_dlim']
F_OBS_GAP = F['obs_gap']
F_OBS_PDAMP = F['obs_pdamp']
F_OBS_PPOS = F['obs_ppos']
F_OBS_PRATE = F['obs_prate']
F_OBS_STEP = F['obs_step']
F_PERIOD = F['period']
F_Q0 = F['q0']
F_REST_E = F['rest_e']
F_REST_HYST = F['rest_hyst']
F_REST_LEAK = F['rest_leak']
F_REST_R = F['rest_r']
F_SH_LAT = F['sh_latency']
F_SH_PERIOD = F['sh_period']
IX_ACTS = IX['acts']
IX_APPLIED = IX['applied']
IX_EXACT = IX['exact']
IX_FUZZY = IX['fuzzy']
IX_GAINED = IX['gained']
IX_INTEGRATES = IX['integrates']
IX_MEMORY = IX['memory']
IX_OBSERVER = IX['observer']
IX_OPTIONS = IX['options']
IX_ROW = IX['row']
IX_STEPS = IX['steps']


def unsupported(scenario: Any, name: str) -> str | None:
    """Return why controller ``name`` on ``scenario`` cannot run compiled, or None if it can."""
    arm = scenario.plant.arm
    if arm.n != 2 or arm.active != (0,) or arm.m != 1:
        return 'the compiled loop covers the 2-link arm with joint 0 actuated, one task row'
    config = scenario.config(name)
    if not isinstance(config, LawConfig):
        return f'{name} is not a transpose law (the compiled loop has only those)'
    if config.jacobian != 'model':
        return 'the compiled loop has only jacobian: model'
    if config.dt != scenario.control_period:
        return 'the law period differs from the control period'
    return None


def _rows(scenario, law):
    """
    Return the float and int parameter rows of one task.

    ``law`` is the task's :class:`fmtej_controller.laws.TaskSpaceController`: which terms it
    has and its filter coefficients are read from it, as its own step decides them.
    """
    p, cfg = scenario.plant, law.config
    fp = np.zeros(len(_F))
    ip = np.zeros(len(_I), dtype=np.int64)
    values = {
        'visc0': p.viscous[0], 'visc1': p.viscous[1], 'coul0': p.coulomb[0],
        'coul1': p.coulomb[1], 'stat0': p.static[0], 'stat1': p.static[1],
        'deadband': p.deadband[0], 'plant_limit': p.torque_limit[0], 'backlash': p.backlash[0],
        'enc0': 2.0 * math.pi / p.encoder_counts[0] if p.encoder_counts[0] > 0 else 0.0,
        'enc1': 2.0 * math.pi / p.encoder_counts[1] if p.encoder_counts[1] > 0 else 0.0,
        'pnoise0': p.position_noise[0], 'pnoise1': p.position_noise[1],
        'vnoise0': p.velocity_noise[0], 'vnoise1': p.velocity_noise[1],
        'sh_period': 1.0 / p.shoulder_rate_hz if p.shoulder_rate_hz > 0 else 0.0,
        'sh_latency': p.shoulder_latency_s, 'sh_jitter': p.shoulder_jitter_s,
        'el_period': 1.0 / p.elbow_rate_hz if p.elbow_rate_hz > 0 else 0.0,
        'el_latency': p.elbow_latency_s, 'el_jitter': p.elbow_jitter_s,
        'act_delay': p.actuation_delay_s, 'act_jitter': p.actuation_jitter_s,
        'q0': scenario.q0[0], 'q1': scenario.q0[1], 'qd0': scenario.qd0[0],
        'qd1': scenario.qd0[1], 'period': scenario.control_period,
        'kp': cfg.kp, 'kd': cfg.kd, 'ki': cfg.ki, 'e_max': cfg.e_max, 'de_max': cfg.de_max,
        'limit': cfg.torque_limit,
        'alpha_cmd': law._alpha_cmd, 'alpha_dde': law._alpha_dde, 'fixed_ki': law._fixed_ki,
        'filter_hz': cfg.filter_cutoff_hz, 'dde_hz': cfg.dde_cutoff_hz, 'ja_min': cfg.ja_min,
        'cfg_dt': cfg.dt, 'mem_time': cfg.memory_time_s, 'mem_limit': cfg.memory_gain_limit,
        'rest_e': cfg.rest_error_m, 'rest_r': cfg.rest_rate_mps,
        'rest_hyst': cfg.rest_hysteresis, 'rest_leak': cfg.rest_leak_s,
    }
    fz = cfg.fuzzy
    values.update({'fz_L': fz.L, 'fz_L1r': fz.L1_rate, 'fz_L2r': fz.L2_rate,
                   'fz_L1a': fz.L1_accel, 'fz_L2a': fz.L2_accel})
    obs = cfg.observer
    if obs is not None:
        values.update({'horizon': obs.horizon_s, 'obs_step': obs.model_step_s,
                       'obs_apos': obs.active_position_tau_s,
                       'obs_arate': obs.active_rate_tau_s, 'obs_dist': obs.disturbance_tau_s,
                       'obs_ppos': obs.passive_position_tau_s,
                       'obs_prate': obs.passive_rate_tau_s, 'obs_pdamp': obs.passive_damping,
                       'obs_dlim': obs.disturbance_limit, 'obs_gap': obs.max_gap_s})
    for key, value in values.items():
        fp[F[key]] = value
    ints = {'substeps': p.substeps, 'splits': p.event_splits,
            'sticky': sum(1 << i for i in p._sticky),
            'steps': int(round(scenario.duration / scenario.control_period)),
            'acts': law._acts, 'integrates': law._integrates, 'memory': law._memory,
            'fuzzy': law._fuzzy is not None, 'applied': cfg.memory_source == 'applied',
            'options': law._options,
            'exact': cfg.rate_discretisation == 'exact',
            'gained': cfg.integral_form == 'integral_of_gained_error',
            'observer': obs is not None, 'row': p.arm.task_rows[0]}
    for key, value in ints.items():
        ip[IX[key]] = int(value)
    return fp, ip


def _streams(scenario):
    """Return the run's normal and uniform draws, in the order the Python path takes them."""
    p, seed = scenario.plant, scenario.seed
    steps = int(round(scenario.duration / scenario.control_period))
    # Sensor readings: one at the start, one per tick of an every-tick channel, one per
    # sample of a scheduled one (and as many for the other channel read with it).
    samples = 0
    for rate in (p.shoulder_rate_hz, p.elbow_rate_hz):
        samples += steps + 2 if rate == 0 else int(scenario.duration * rate) + 3
    noisy = sum(1 for s in p.position_noise + p.velocity_noise if s > 0)
    draws = (samples + 1) * noisy
    rng = np.random.default_rng(seed)
    blocks = [rng.standard_normal(4096)[::-1] for _ in range(draws // 4096 + 1)]
    # (4 zeros beyond: measure() checks for room for one reading's four draws)
    normals = np.concatenate(blocks + [np.zeros(4)])
    jitter = np.random.default_rng([int(seed), 0x100b])
    uniforms = jitter.random(samples + steps + 2)
    return normals, uniforms


@lru_cache(maxsize=8)
def _reference(trajectory, period, steps, horizon):
    """Return x_d, x_d', x_d'' at each tick and at each tick + horizon, as the runner asks."""
    ticks = [at_stamp_resolution(k * period) for k in range(steps)]
    table = np.empty((steps, 6))
    for k, now in enumerate(ticks):
        table[k, 0:3] = [v[0] for v in trajectory.sample(now)]
        table[k, 3:6] = ([v[0] for v in trajectory.sample(now + horizon)] if horizon
                         else table[k, 0:3])
    return np.array(ticks), table


@lru_cache(maxsize=None)
def _kernel(gravity):
    """Return the compiled loop for the 2-link chain module with or without gravity."""
    import numba
    chain = chain_module(2, gravity)
    njit = numba.njit(cache=False, fastmath=False, error_model='python')
    rk4_0, rk4_1, rk4_2, rk4_3 = (njit(getattr(chain, f'rk4_{m}')) for m in range(4))
    hold_1, hold_2, hold_3 = (njit(getattr(chain, f'hold_{m}')) for m in (1, 2, 3))
    dynamics, kinematics = njit(chain.dynamics), njit(chain.kinematics)
    task_x, task_y = njit(chain.task_terms_0_x), njit(chain.task_terms_0_y)
    # The equations' own functions, compiled: one function per equation for both paths.
    soft_switch_gain = njit(laws.soft_switch_gain)             # eq. (10)
    fuzzy_tuned_gains = njit(laws.fuzzy_tuned_gains)           # eq. (13)
    task_force = njit(laws.task_force)                         # eq. (12)
    sampled_damping_gain = njit(laws.sampled_damping_gain)
    continuous_memory = njit(laws.continuous_memory)
    low_pass_coefficient = njit(laws.low_pass_coefficient)
    share = njit(observer.correction_share)
    actuator_output = njit(plant_mod.actuator_output)
    error_pair = njit(fuzzy_mod._error_pair)
    four_pair = njit(fuzzy_mod._four_pair)
    fire = njit(fuzzy_mod._fire)
    centroid_of = njit(fuzzy_mod.centroid_of)
    inf, nan = math.inf, math.nan

    @numba.njit(cache=False)
    def sign(v):
        return (v > 0.0) - (v < 0.0)

    @numba.njit(cache=False)
    def rk4(x, drive, visc, h, mask, k):
        if mask == 0:
            return rk4_0(x, drive, visc, h, k)
        if mask == 1:
            return rk4_1(x, drive, visc, h, k)
        if mask == 2:
            return rk4_2(x, drive, visc, h, k)
        return rk4_3(x, drive, visc, h, k)

    @numba.njit(cache=False)
    def release(fp, x, tau0, stuck, k):
        """
        Plant._release: the new stuck mask and the released joints' directions (0: not).

        Scalars, no lists: this runs in every substep of a run with stiction.
        """
        visc0, visc1, coul0, coul1, stat0, stat1 = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5]
        rd0 = 0
        rd1 = 0
        while stuck != 0:
            f0 = tau0
            f1 = 0.0
            v = x[2]
            if v != 0.0 or rd0 != 0:
                d = rd0 if rd0 != 0 else sign(v)
                f0 -= coul0 * d + visc0 * v
            v = x[3]
            if v != 0.0 or rd1 != 0:
                d = rd1 if rd1 != 0 else sign(v)
                f1 -= coul1 * d + visc1 * v
            worst, worst_ratio, worst_dir = -1, 1.0, 0
            if stuck == 1:
                h = hold_1(x, (f0, f1), k)[0]
                ratio = abs(h) / stat0
                if ratio > worst_ratio:
                    worst, worst_ratio, worst_dir = 0, ratio, (-1 if h > 0 else 1)
            elif stuck == 2:
                h = hold_2(x, (f0, f1), k)[0]
                ratio = abs(h) / stat1
                if ratio > worst_ratio:
                    worst, worst_ratio, worst_dir = 1, ratio, (-1 if h > 0 else 1)
            else:
                hs = hold_3(x, (f0, f1), k)
                ratio = abs(hs[0]) / stat0
                if ratio > worst_ratio:
                    worst, worst_ratio, worst_dir = 0, ratio, (-1 if hs[0] > 0 else 1)
                ratio = abs(hs[1]) / stat1
                if ratio > worst_ratio:
                    worst, worst_ratio, worst_dir = 1, ratio, (-1 if hs[1] > 0 else 1)
            if worst < 0:
                break
            stuck &= ~(1 << worst)
            if worst == 0:
                rd0 = worst_dir
            else:
                rd1 = worst_dir
        return stuck, rd0, rd1

    @numba.njit(cache=False)
    def substep(fp, ip, ps, pi, x, tau0, h, k):
        """Plant._substep; x (4) updated in place, ps[0] the plant's time, pi[0] stuck."""
        visc = (fp[0], fp[1])
        coul0, coul1 = fp[2], fp[3]
        sticky = ip[2]
        s0 = (sticky & 1) != 0
        s1 = (sticky & 2) != 0
        dir0 = 0
        dir1 = 0
        remaining = h
        for splits_left in range(ip[1], -1, -1):
            drive0 = tau0
            drive1 = 0.0
            if s0:
                dir0 = sign(x[2])
                drive0 -= coul0 * dir0
            if s1:
                dir1 = sign(x[3])
                drive1 -= coul1 * dir1
            mask = 0
            if pi[0] != 0:
                stuck, rd0, rd1 = release(fp, x, tau0, pi[0], k)
                pi[0] = stuck
                if rd0 != 0:
                    dir0 = rd0
                    drive0 = tau0 - coul0 * rd0
                if rd1 != 0:
                    dir1 = rd1
                    drive1 = 0.0 - coul1 * rd1
                mask = stuck
            xt = (x[0], x[1], x[2], x[3])
            dr = (drive0, drive1)
            r = rk4(xt, dr, visc, remaining, mask, k)
            a0, a1, a2, a3 = r[0], r[1], r[2], r[3]
            first, frac = -1, 1.0
            if s0 and not (pi[0] & 1) and a2 * dir0 <= 0.0:
                v0, v1 = xt[2], a2
                f = v0 / (v0 - v1) if v0 != v1 else 0.0
                if splits_left == 0:
                    a2 = 0.0
                    pi[0] |= 1
                elif f < frac or first < 0:
                    first, frac = 0, f
            if s1 and not (pi[0] & 2) and a3 * dir1 <= 0.0:
                v0, v1 = xt[3], a3
                f = v0 / (v0 - v1) if v0 != v1 else 0.0
                if splits_left == 0:
                    a3 = 0.0
                    pi[0] |= 2
                elif f < frac or first < 0:
                    first, frac = 1, f
            if first < 0:
                x[0], x[1], x[2], x[3] = a0, a1, a2, a3
                ps[0] += remaining
                return
            if frac < 1.0:
                r = rk4(xt, dr, visc, frac * remaining, mask, k)
                a0, a1, a2, a3 = r[0], r[1], r[2], r[3]
            if first == 0:
                a2 = 0.0
            else:
                a3 = 0.0
            pi[0] |= 1 << first
            x[0], x[1], x[2], x[3] = a0, a1, a2, a3
            ps[0] += frac * remaining
            remaining -= frac * remaining

    @numba.njit(cache=False)
    def plant_step(fp, ip, ps, pi, x, u, dt, k):
        """Plant.step; returns the applied torque, or nan when the state is not finite."""
        tau_a = actuator_output(u, fp[6], fp[7])
        h = dt / ip[0]
        for _ in range(ip[0]):
            substep(fp, ip, ps, pi, x, tau_a, h, k)
        if not math.isfinite(x[0] + x[1] + x[2] + x[3]):
            return nan
        return tau_a

    @numba.njit(cache=False)
    def measure(fp, ps, pi, x, normals, out):
        """Plant.measure into out = (q0, q1, qd0, qd1); False when the normals ran out."""
        if pi[1] + 4 > normals.shape[0]:
            return False
        q0, q1, w0, w1 = x[0], x[1], x[2], x[3]
        half = 0.5 * fp[8]
        if fp[8] > 0:
            side = min(q0 + half, max(q0 - half, ps[1]))
            ps[1] = side
            q0 = side
        if fp[9] > 0:
            q0 = fp[9] * np.rint(q0 / fp[9])
        if fp[10] > 0:
            q1 = fp[10] * np.rint(q1 / fp[10])
        if fp[11] > 0:
            q0 += fp[11] * normals[pi[1]]
            pi[1] += 1
        if fp[12] > 0:
            q1 += fp[12] * normals[pi[1]]
            pi[1] += 1
        if fp[13] > 0:
            w0 += fp[13] * normals[pi[1]]
            pi[1] += 1
        if fp[14] > 0:
            w1 += fp[14] * normals[pi[1]]
            pi[1] += 1
        out[0], out[1], out[2], out[3] = q0, q1, w0, w1
        return True

    # --- observer -------------------------------------------------------------------------
    # os_: [anchor_t, anchor_x0..3, d, last_fused0, last_fused1, latest0, latest1, u0,
    #       first_stamp0, first_stamp1, first_q0, first_q1, first_qd0, first_qd1]
    # oi: [anchor set, first set bits, pending count, command head, command tail]

    @numba.njit(cache=False)
    def obs_reset(os_, oi):
        os_[0] = nan
        os_[5] = 0.0
        os_[6] = nan
        os_[7] = nan
        os_[8] = -inf
        os_[9] = -inf
        os_[10] = 0.0
        oi[0] = 0
        oi[1] = 0
        oi[2] = 0
        oi[3] = 0
        oi[4] = 0

    @numba.njit(cache=False)
    def command_at(os_, oi, cw, cu, t):
        u, nxt = os_[10], inf
        for c in range(oi[3], oi[4]):
            if cw[c] <= t:
                u = cu[c]
            else:
                nxt = cw[c]
                break
        return u, nxt

    @numba.njit(cache=False)
    def propagate(fp, os_, oi, cw, cu, x, d, t0, t1, k):
        h_max = fp[F_OBS_STEP]
        visc = (0.0, fp[F_OBS_PDAMP])
        t = t0
        while t1 - t > 1e-9:
            u, nxt = command_at(os_, oi, cw, cu, t)
            end = min(t1, nxt)
            span = end - t
            steps = max(1, math.ceil(span / h_max - 1e-9))
            h = span / steps
            drive = (u + d, 0.0)
            for _ in range(steps):
                x = rk4_0(x, drive, visc, h, k)
            t = end
        return x

    @numba.njit(cache=False)
    def fuse(fp, x, d, stamp, j, qj, qdj, last, k):
        """StateObserver._fuse of one joint's sample; returns (x, d)."""
        previous = last[j]
        gap = stamp - previous if not math.isnan(previous) else inf
        x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
        if j == 0:
            rate_innovation = qdj - x2
            x0 += share(gap, fp[F_OBS_APOS]) * (qj - x0)
            x2 += share(gap, fp[F_OBS_ARATE]) * rate_innovation
            if fp[F_OBS_DIST] > 0.0 and math.isfinite(gap) and gap > 0.0:
                H, _ = dynamics((x0, x1), (x2, x3), k)
                lim = fp[F_OBS_DLIM]
                change = share(gap, fp[F_OBS_DIST]) * H[0] * rate_innovation / gap
                d = min(lim, max(-lim, d + change))
        else:
            rate_innovation = qdj - x3
            x1 += share(gap, fp[F_OBS_PPOS]) * (qj - x1)
            x3 += share(gap, fp[F_OBS_PRATE]) * rate_innovation
        last[j] = stamp
        return (x0, x1, x2, x3), d

    @numba.njit(cache=False)
    def fold(fp, os_, oi, cw, cu, pst, pj, pq, pqd, k):
        horizon = min(os_[8], os_[9])
        if horizon <= os_[0]:
            return
        x = (os_[1], os_[2], os_[3], os_[4])
        d, t = os_[5], os_[0]
        last = np.array([os_[6], os_[7]])
        keep = 0
        for c in range(oi[2]):
            if pst[c] <= horizon:
                x = propagate(fp, os_, oi, cw, cu, x, d, t, pst[c], k)
                t = pst[c]
                x, d = fuse(fp, x, d, pst[c], pj[c], pq[c], pqd[c], last, k)
            else:
                pst[keep], pj[keep], pq[keep], pqd[keep] = pst[c], pj[c], pq[c], pqd[c]
                keep += 1
        oi[2] = keep
        os_[1], os_[2], os_[3], os_[4] = x
        os_[0] = t
        os_[5] = d
        os_[6], os_[7] = last[0], last[1]
        while oi[4] - oi[3] > 1 and cw[oi[3] + 1] <= t:
            os_[10] = cu[oi[3]]
            oi[3] += 1
        if oi[4] > oi[3] and cw[oi[3]] <= t:
            os_[10] = cu[oi[3]]
            oi[3] += 1

    @numba.njit(cache=False)
    def obs_sample(fp, os_, oi, cw, cu, pst, pj, pq, pqd, j, q, qd, stamp, k):
        """StateObserver.sample of one joint; returns False when its buffer overflowed."""
        for _ in range(2):
            os_[8 + j] = max(os_[8 + j], stamp)
            if oi[0] == 0:
                os_[11 + j] = stamp
                os_[13 + j] = q
                os_[15 + j] = qd
                oi[1] |= 1 << j
                if oi[1] == 3:
                    os_[0] = max(os_[11], os_[12])
                    os_[1], os_[2] = os_[13], os_[14]
                    os_[3], os_[4] = os_[15], os_[16]
                    os_[6], os_[7] = os_[11], os_[12]
                    oi[0] = 1
                return True
            if abs(stamp - os_[0]) > fp[F_OBS_GAP]:
                obs_reset(os_, oi)
                continue
            if stamp < os_[0]:
                return True
            c = oi[2]
            if c >= PENDING:
                return False
            # Insert after every sample with a key (stamp, joint) <= this one's (stable).
            while c > 0 and (pst[c - 1] > stamp or (pst[c - 1] == stamp and pj[c - 1] > j)):
                pst[c], pj[c], pq[c], pqd[c] = pst[c - 1], pj[c - 1], pq[c - 1], pqd[c - 1]
                c -= 1
            pst[c], pj[c], pq[c], pqd[c] = stamp, j, q, qd
            oi[2] += 1
            fold(fp, os_, oi, cw, cu, pst, pj, pq, pqd, k)
            return True
        return True

    @numba.njit(cache=False)
    def obs_command(fp, os_, oi, cw, cu, u, t):
        last = cu[oi[4] - 1] if oi[4] > oi[3] else os_[10]
        if u != last:
            if oi[4] >= PENDING:          # compact: the popped ones are not needed
                live = oi[4] - oi[3]
                for c in range(live):
                    cw[c], cu[c] = cw[oi[3] + c], cu[oi[3] + c]
                oi[3], oi[4] = 0, live
                if live >= PENDING:
                    return False
            cw[oi[4]] = t + fp[F_HORIZON]
            cu[oi[4]] = u
            oi[4] += 1
        return True

    @numba.njit(cache=False)
    def estimate(fp, os_, oi, cw, cu, pst, pj, pq, pqd, now, k):
        """StateObserver.estimate: (ok, q0, q1, qd0, qd1)."""
        if oi[0] == 0:
            return False, nan, nan, nan, nan
        if abs(now + fp[F_HORIZON] - os_[0]) > fp[F_OBS_GAP]:
            return False, nan, nan, nan, nan
        x = (os_[1], os_[2], os_[3], os_[4])
        d = os_[5]
        last = np.array([os_[6], os_[7]])
        t = os_[0]
        for c in range(oi[2]):
            x = propagate(fp, os_, oi, cw, cu, x, d, t, pst[c], k)
            t = pst[c]
            x, d = fuse(fp, x, d, pst[c], pj[c], pq[c], pqd[c], last, k)
        x = propagate(fp, os_, oi, cw, cu, x, d, t, now + fp[F_HORIZON], k)
        return True, x[0], x[1], x[2], x[3]

    # --- fuzzy tuner --------------------------------------------------------------------

    @numba.njit(cache=False)
    def fuzzy(fp, rules1, rules2, c1, c2, e, de, dde):
        """FuzzyGainTuner.evaluate: (D1, D2)."""
        _, en, ep = error_pair(e, fp[F_FZ])
        kr, r0, r1 = four_pair(de, fp[F_FZ + 1], fp[F_FZ + 2])
        ka, a0, a1 = four_pair(dde, fp[F_FZ + 3], fp[F_FZ + 4])
        wn, wp = fire(rules1[kr, ka], r0, r1, a0, a1)
        d1 = centroid_of(wn, wp, c1[0], c1[1], c1[2], c1[3], c1[4], c1[5], c1[6], c1[7])
        wn, wp = fire(rules2[0, kr], en, ep, r0, r1)
        return d1, centroid_of(wn, wp, c2[0], c2[1], c2[2], c2[3], c2[4], c2[5], c2[6], c2[7])

    # --- the law --------------------------------------------------------------------------
    # cs: [integral, tau_prev, de_prev (nan: none), dde, filtered, memory_state, at_rest]

    @numba.njit(cache=False)
    def compute(fp, ip, rules1, rules2, cc, cs, q, qd, xd, xdd, dt_in, k):
        """TaskSpaceController.compute: (ok, tau, det, degenerate)."""
        if not math.isfinite(q[0] + q[1] + qd[0] + qd[1]):
            return False, 0.0, nan, False
        qq = (q[0], q[1])
        if ip[IX_ROW] == 1:
            xs, J, ja = task_y(qq, k)
        else:
            xs, J, ja = task_x(qq, k)
        det = ja[0]
        degenerate = abs(det) < fp[F_JA_MIN]
        cfg_dt = fp[F_CFG_DT]
        if math.isnan(dt_in) or dt_in == cfg_dt:
            dt, alpha_cmd, alpha_dde = cfg_dt, fp[F_ALPHA_CMD], fp[F_ALPHA_DDE]
        elif not dt_in > 0.0:
            return False, 0.0, nan, False
        else:
            dt = dt_in
            alpha_cmd = low_pass_coefficient(fp[F_FILTER_HZ], dt)
            alpha_dde = low_pass_coefficient(fp[F_DDE_HZ], dt)
        integrate = ip[IX_INTEGRATES] != 0 and not degenerate
        acts = ip[IX_ACTS] != 0
        rate = xdd
        rate -= J[0] * qd[0]
        rate -= J[1] * qd[1]
        e = xd - xs[0]
        de = rate
        de_prev = cs[2]
        kp = fp[F_KP]
        tau_hat = 0.0
        if ip[IX_OPTIONS] != 0:
            inertia = -1.0
            exact = ip[IX_EXACT] != 0
            if exact:
                H, _ = dynamics(qq, (qd[0], qd[1]), k)
                inv0 = 1.0 / H[3]
                x0 = H[2] * inv0
                haa = H[0] - H[1] * x0
                j = ja[0]
                inertia = haa / (j * j) if j != 0.0 else inf
            gained = ip[IX_GAINED] != 0
            if not math.isnan(de_prev):
                cs[3] += alpha_dde * ((de - de_prev) / dt - cs[3])
            if acts:
                kd, ki = fp[F_KD], fp[F_FIXED_KI]
                if ip[IX_FUZZY] != 0:
                    d1, d2 = fuzzy(fp, rules1, rules2, cc[0], cc[1], e, de, cs[3])
                    ki, kd = fuzzy_tuned_gains(d1, d2, fp[F_KI], fp[F_KD])
                if exact:
                    kd = sampled_damping_gain(kd, inertia, dt)
                rest = False
                if fp[F_REST_E] > 0:
                    widen = fp[F_REST_HYST] if cs[6] != 0.0 else 1.0
                    rest = (abs(e) < widen * fp[F_REST_E] and abs(de) < widen * fp[F_REST_R])
                    cs[6] = 1.0 if rest else 0.0
                leak = (math.exp(-dt / fp[F_REST_LEAK]) if rest and fp[F_REST_LEAK] > 0
                        and not degenerate else 1.0)
                if integrate and not rest:
                    cs[0] += (ki * e if gained else e) * dt
                elif leak < 1.0:
                    cs[0] *= leak
                icmd = cs[0] if gained else ki * cs[0]
                p = kp * e + kd * de + icmd
                mem = 0.0
                if ip[IX_MEMORY] != 0:
                    kt = min(soft_switch_gain(e, de, fp[F_E_MAX], fp[F_DE_MAX]),
                             fp[F_MEM_LIMIT])
                    T = fp[F_MEM_TIME]
                    if T > 0:
                        mem = cs[5]
                        if not (rest or degenerate):
                            previous_p = cs[1] - mem
                            mem = continuous_memory(mem, previous_p, kt, dt, T)
                    elif rest or degenerate:
                        mem = cs[5]
                    else:
                        mem = kt * cs[1]
                    if leak < 1.0:
                        mem *= leak
                    cs[5] = mem
                tau_hat = p + mem
        else:
            if not math.isnan(de_prev):
                cs[3] += alpha_dde * ((de - de_prev) / dt - cs[3])
            if integrate:
                cs[0] += e * dt
            if acts:
                kd, ki, kt = fp[F_KD], fp[F_FIXED_KI], 0.0
                if ip[IX_FUZZY] != 0:
                    d1, d2 = fuzzy(fp, rules1, rules2, cc[0], cc[1], e, de, cs[3])
                    ki, kd = fuzzy_tuned_gains(d1, d2, fp[F_KI], fp[F_KD])
                if ip[IX_MEMORY] != 0:
                    kt = soft_switch_gain(e, de, fp[F_E_MAX], fp[F_DE_MAX])
                tau_hat = task_force(e, de, cs[0], cs[1], kp, kd, ki, kt)
        cs[2] = de
        tau_raw = ja[0] * tau_hat
        limit = fp[F_LIMIT]
        sat = limit if tau_raw > limit else (-limit if tau_raw < -limit else tau_raw)
        cs[4] += alpha_cmd * (sat - cs[4])
        tau = cs[4]
        if not degenerate:
            cs[1] = tau / ja[0] if ip[IX_APPLIED] != 0 else tau_hat
        return True, tau, det, degenerate

    # --- the loop -----------------------------------------------------------------------

    @numba.njit(cache=False)
    def take(fp, ch, t, qv, qdv, unif, ui, qst, qdl, qq, qqd, qh, qt, last_delivery):
        """_Channel.take into the channel's ring; returns False on overflow."""
        delivery = t + fp[F_SH_LAT + 3 * ch]
        jitter = fp[F_SH_LAT + 3 * ch + 1]
        if ui[0] >= unif.shape[0]:
            return False
        if jitter:
            delivery += jitter * unif[ui[0]]
            ui[0] += 1
        delivery = max(delivery, last_delivery[ch])
        last_delivery[ch] = delivery
        if qt[ch] - qh[ch] >= QUEUE:
            return False
        s = qt[ch] % QUEUE
        qst[ch, s], qdl[ch, s], qq[ch, s], qqd[ch, s] = t, delivery, qv, qdv
        qt[ch] += 1
        return True

    @numba.njit(cache=False)
    def run(fp, ip, k, rules1, rules2, cc, ticks, ref, normals, unif, log_y, log_cmd, log_app,
            log_ja, log_flags):
        """One closed loop; returns (status, law steps): status 0 ran, else where it stopped."""
        steps = ip[IX_STEPS]
        period = fp[F_PERIOD]
        x = np.array([fp[F_Q0], fp[F_Q0 + 1], fp[F_Q0 + 2], fp[F_Q0 + 3]])
        ps = np.array([0.0, x[0]])          # plant time, encoder side
        pi = np.zeros(2, dtype=np.int64)     # stuck mask, normal index
        for i in range(2):
            if (ip[2] & (1 << i)) and x[2 + i] == 0.0:
                pi[0] |= 1 << i
        ui = np.zeros(1, dtype=np.int64)
        # sensor loop
        ch_period = (fp[F_SH_PERIOD], fp[F_SH_PERIOD + 3])
        count = np.zeros(2, dtype=np.int64)
        last_delivery = np.array([-inf, -inf])
        qst = np.empty((2, QUEUE))
        qdl = np.empty((2, QUEUE))
        qq = np.empty((2, QUEUE))
        qqd = np.empty((2, QUEUE))
        qh = np.zeros(2, dtype=np.int64)
        qt = np.zeros(2, dtype=np.int64)
        pw = np.empty(QUEUE)
        pu = np.empty(QUEUE)
        ph, pt = 0, 0
        last_apply = -inf
        u_act = 0.0
        tau_applied = 0.0
        meas = np.empty(4)
        # controller and observer
        sq = np.array([nan, nan])
        sqd = np.array([nan, nan])
        sstamp = np.array([nan, nan])
        last_stamp = nan
        refused = nan
        cs = np.array([0.0, 0.0, nan, 0.0, 0.0, 0.0, 0.0])
        os_ = np.zeros(17)
        oi = np.zeros(5, dtype=np.int64)
        obs_reset(os_, oi)
        cw = np.empty(PENDING)
        cu = np.empty(PENDING)
        pst = np.empty(PENDING)
        pj = np.empty(PENDING, dtype=np.int64)
        pq = np.empty(PENDING)
        pqd = np.empty(PENDING)
        observer = ip[IX_OBSERVER] != 0
        have_out = False
        out_tau, out_det, out_deg = 0.0, nan, False
        law_steps = 0
        # the first readings, at t = 0
        if not measure(fp, ps, pi, x, normals, meas):
            return 6, 0
        for ch in range(2):
            if not take(fp, ch, ps[0], meas[ch], meas[2 + ch], unif, ui, qst, qdl, qq, qqd,
                        qh, qt, last_delivery):
                return 6, 0
            count[ch] += 1
        for kk in range(steps):
            # deliveries
            tnow = ps[0] + TIME_EPS
            for ch in range(2):
                while qt[ch] > qh[ch] and qdl[ch, qh[ch] % QUEUE] <= tnow:
                    s = qh[ch] % QUEUE
                    qh[ch] += 1
                    stamp = np.rint(qst[ch, s] * 1e9) * 1e-9
                    sq[ch], sqd[ch], sstamp[ch] = qq[ch, s], qqd[ch, s], stamp
                    if observer:
                        if not obs_sample(fp, os_, oi, cw, cu, pst, pj, pq, pqd, ch,
                                          qq[ch, s], qqd[ch, s], stamp, k):
                            return 5, law_steps
            stamp = sstamp[0]
            stepped = not (math.isnan(sstamp[0]) or math.isnan(sstamp[1])
                           or stamp == refused) and stamp != last_stamp
            if stepped:
                now = np.rint(ps[0] * 1e9) * 1e-9
                if now != ticks[kk]:
                    return 2, law_steps        # the reference table is for other instants
                h = period if math.isnan(last_stamp) else stamp - last_stamp
                if not h > 0.0:
                    return 3, law_steps
                dt = nan if abs(h - period) <= 1e-9 * period else h
                ok = False
                e0 = e1 = e2 = e3 = nan
                if observer:
                    ok, e0, e1, e2, e3 = estimate(fp, os_, oi, cw, cu, pst, pj, pq, pqd, now, k)
                if ok:
                    qv = (e0, e1)
                    qdv = (e2, e3)
                    xd, xdd = ref[kk, 3], ref[kk, 4]
                else:
                    qv = (sq[0], sq[1])
                    qdv = (sqd[0], sqd[1])
                    xd, xdd = ref[kk, 0], ref[kk, 1]
                ok, tau, det, deg = compute(fp, ip, rules1, rules2, cc, cs, qv, qdv, xd, xdd, dt,
                                            k)
                if not ok:
                    return 4, law_steps
                last_stamp = stamp
                law_steps += 1
                if observer:
                    if not obs_command(fp, os_, oi, cw, cu, tau, now):
                        return 5, law_steps
                have_out = True
                out_tau, out_det, out_deg = tau, det, deg
                # SensorLoop.command
                last_u = pu[(pt - 1) % QUEUE] if pt > ph else u_act
                if tau != last_u:
                    when = ps[0] + fp[F_ACT_DELAY]
                    if fp[F_ACT_DELAY + 1]:
                        if ui[0] >= unif.shape[0]:
                            return 6, law_steps
                        when += fp[F_ACT_DELAY + 1] * unif[ui[0]]
                        ui[0] += 1
                    when = max(when, last_apply)
                    last_apply = when
                    if when <= ps[0] + TIME_EPS:
                        u_act = tau
                    else:
                        if pt - ph >= QUEUE:
                            return 5, law_steps
                        pw[pt % QUEUE] = when
                        pu[pt % QUEUE] = tau
                        pt += 1
            # log
            kin = kinematics((x[0], x[1]), k)
            log_y[kk] = kin[0] if ip[IX_ROW] == 0 else kin[1]
            log_cmd[kk] = out_tau if have_out else 0.0
            log_ja[kk] = out_det
            log_flags[kk] = (1 if out_deg else 0) + (2 if stepped else 0)
            # SensorLoop.advance(period)
            t_end = ps[0] + period
            fast = not (pt > ph and pw[ph % QUEUE] < t_end - TIME_EPS)
            for ch in range(2):
                if ch_period[ch] and count[ch] * ch_period[ch] < t_end - TIME_EPS:
                    fast = False
            if fast:
                tau_applied = plant_step(fp, ip, ps, pi, x, u_act, period, k)
                if math.isnan(tau_applied):
                    return 1, law_steps
                t_end = ps[0]
            while True:
                t = ps[0]
                target = t_end
                for ch in range(2):
                    if ch_period[ch]:
                        target = min(target, count[ch] * ch_period[ch])
                if pt > ph:
                    target = min(target, pw[ph % QUEUE])
                if target - t > TIME_EPS:
                    tau_applied = plant_step(fp, ip, ps, pi, x, u_act, target - t, k)
                    if math.isnan(tau_applied):
                        return 1, law_steps
                if pt > ph and pw[ph % QUEUE] <= ps[0] + TIME_EPS:
                    while pt > ph and pw[ph % QUEUE] <= ps[0] + TIME_EPS:
                        u_act = pu[ph % QUEUE]
                        ph += 1
                due0 = ch_period[0] and count[0] * ch_period[0] <= ps[0] + TIME_EPS
                due1 = ch_period[1] and count[1] * ch_period[1] <= ps[0] + TIME_EPS
                if due0 or due1:
                    if not measure(fp, ps, pi, x, normals, meas):
                        return 6, law_steps
                    for ch in range(2):
                        if (due0 if ch == 0 else due1):
                            if not take(fp, ch, ps[0], meas[ch], meas[2 + ch], unif, ui, qst,
                                        qdl, qq, qqd, qh, qt, last_delivery):
                                return 5, law_steps
                            count[ch] += 1
                if ps[0] >= t_end - TIME_EPS:
                    break
            # SensorLoop._sample_now once more, written out as above: a helper taking these
            # arrays, inlined or not, made a run twice as slow when tried.
            every0 = not ch_period[0]
            every1 = not ch_period[1]
            if every0 or every1:
                if not measure(fp, ps, pi, x, normals, meas):
                    return 6, law_steps
                for ch in range(2):
                    if (every0 if ch == 0 else every1):
                        if not take(fp, ch, ps[0], meas[ch], meas[2 + ch], unif, ui, qst,
                                    qdl, qq, qqd, qh, qt, last_delivery):
                            return 5, law_steps
                        count[ch] += 1
            log_app[kk] = tau_applied
        return 0, law_steps

    # Compile now (numba compiles at the first call): a forked worker then inherits the code.
    empty = np.zeros(1)
    run(np.zeros(len(_F)), np.zeros(len(_I), dtype=np.int64),
        np.zeros(len(chain.constants(tuple(range(9))))), np.zeros((3, 3, 4), dtype=np.bool_),
        np.zeros((1, 3, 4), dtype=np.bool_), np.ones((2, 8)), empty, np.zeros((1, 6)),
        np.zeros(8),
        np.zeros(4), empty, empty, empty, empty, np.zeros(1, dtype=np.int8))
    return run


assert F['q0'] + 3 == F['qd1'] and F['sh_latency'] + 3 == F['el_latency']
assert F['act_delay'] + 1 == F['act_jitter'] and F['fz_L'] + 4 == F['fz_L2a']
assert F['sh_period'] + 3 == F['el_period']


def _fuzzy_tables(law):
    """Return the rule patterns of D1 and D2 and their centroids' constants."""
    fz = law.config.fuzzy
    tuner = law._fuzzy or FuzzyGainTuner(fz)     # (a law without fuzzy gains never reads them)
    r1 = np.array(tuner._d1_rules, dtype=np.bool_)
    r2 = np.array(tuner._d2_rules, dtype=np.bool_)
    cc = np.array([centroid_constants(*fz.d1_range, fz.output_spread),
                   centroid_constants(*fz.d2_range, fz.output_spread)])
    return r1, r2, cc


def prepare(tasks: Sequence[tuple[Any, str, Any]]) -> None:
    """Compile the loops the tasks need (before forking workers, which then inherit them)."""
    for gravity in {scenario.plant.arm.gravity != 0.0 for _, name, scenario in tasks
                    if unsupported(scenario, name) is None}:
        _kernel(gravity)


STOPS = {1: 'the state stopped being finite', 2: 'a step fell off the tick grid',
         3: 'a sample was not newer than the last', 4: 'a measurement was refused',
         5: 'a queue overflowed', 6: 'the random streams ran out'}
"""Why a compiled run stopped (its task then runs on the Python path)."""


def run_tasks(tasks: Sequence[tuple[Any, str, Any]]) -> tuple[dict[Any, dict[str, Any]],
                                                              list[tuple[Any, str, Any]]]:
    """
    Run the tasks the compiled loop covers; return ({key: metrics}, the tasks left over).

    The left-over ones are those :func:`unsupported` refuses and those whose compiled run
    stopped; the caller runs them on the Python path.
    """
    done: dict[Any, dict[str, Any]] = {}
    left = []
    for key, name, scenario in tasks:
        if unsupported(scenario, name) is not None:
            left.append((key, name, scenario))
            continue
        wall = time.perf_counter()
        arm = scenario.plant.arm
        run = _kernel(arm.gravity != 0.0)
        law = scenario.controller(name)
        fp, ip = _rows(scenario, law)
        k = np.array(chain_constants(arm))
        r1, r2, cc = _fuzzy_tables(law)
        steps = int(ip[IX['steps']])
        horizon = float(fp[F['horizon']]) if ip[IX['observer']] else 0.0
        ticks, ref = _reference(scenario.trajectory, scenario.control_period, steps, horizon)
        normals, uniforms = _streams(scenario)
        log_y, log_cmd, log_app, log_ja = (np.zeros(steps) for _ in range(4))
        log_flags = np.zeros(steps, dtype=np.int8)
        status, law_steps = run(fp, ip, k, r1, r2, cc, ticks, ref, normals, uniforms, log_y,
                                log_cmd, log_app, log_ja, log_flags)
        if status != 0:
            left.append((key, name, scenario))
            continue
        wall = time.perf_counter() - wall
        done[key] = _metrics(scenario, law.config, ticks, ref, log_y, log_cmd, log_app,
                             log_ja, log_flags, law_steps, wall)
    return done, left


def _metrics(scenario, cfg, ticks, ref, log_y, log_cmd, log_app, log_ja, log_flags,
             law_steps, wall):
    """Return the run's metrics (run_metrics') from the compiled loop's logs."""
    arm = scenario.plant.arm
    coord = arm.task[0]
    y_des = ref[:, 0]
    cols = {'t': ticks, coord: log_y, f'{coord}_des': y_des, 'e_true': y_des - log_y,
            'tau_cmd': log_cmd, 'tau_applied': log_app, 'ja_eff': log_ja,
            'degenerate': (log_flags & 1).astype(float)}
    metrics = run_metrics(cols, arm, scenario.trajectory, scenario.metrics, cfg.torque_limit)
    metrics.update({'wall_time_s': wall,
                    'real_time_factor': scenario.duration / wall if wall > 0 else math.inf,
                    'law_steps': int(law_steps)})
    return metrics
