"""
``fmtej-study-drive``: what the serial drive costs the closed loop, part by part (issue #6).

Paper case 2 on the rig preset, stepped in lockstep (no ROS, no timers): the fuzzy MTEJ law
every ``period`` s, the plant at 1 kHz, and the shoulder either read off the plant
(``direct``, :meth:`fmtej_sim.plant.Plant.measure`: the rig preset's encoder and speed noise)
or through :class:`fmtej_controller.faulhaber.DriveCycle` over the emulated motion controller on
a real pty (``serial``: POS counts, GN in whole rpm, the torque made by U through the emulated
motor and its back-EMF). The command reaches the plant ``delay`` s after the reading (whole
plant steps), which stands for the serial and DDS time of the multi-process loop (the plant
node and the rig emulator measure that delay: their /diagnostics). The serial line runs at
the emulator's byte timing, so a run takes about its simulated time.

Prints one line per configuration: the steady-state error (mean |y_des - y| over the last 2 s,
mm) of each seed and their mean. docs/drive.md quotes the table of
``bash scripts/studies.sh drive``.
"""

import argparse
from typing import Any, TYPE_CHECKING

from fmtej_sim.progress import bar as progress_bar, enable as enable_progress
import numpy as np

if TYPE_CHECKING:
    from fmtej_sim.plant import PlantParams


Q0 = (-0.68, 1.57)           # the HIL test's start (rad)
FILTER_HZ = 100.0            # the law's command low-pass, as in the nodes' default
PLANT_DT = 1e-3


def case2_law(period: float) -> tuple[Any, 'PlantParams']:
    """Return the fmtej law of case 2 (rig preset, at ``period`` s) and the plant parameters."""
    from fmtej_controller.registry import build_controller
    from fmtej_sim.presets import build_plant, loop_preset, preset_dict
    from fmtej_sim.scenario import apply_override, load_scenario, parse
    scenario = load_scenario('case2')
    for assignment in ('plant=rig', f'control_period={period}',
                       f'controller.filter_cutoff_hz={FILTER_HZ}'):
        apply_override(scenario, assignment)
    # The lockstep loop steps the plant itself: the serial drive is its shoulder path.
    params = build_plant({**preset_dict('rig'), **loop_preset('ideal')})
    return build_controller(params.arm, parse(scenario).config('fmtej')), params


DURATION = 20.0
"""Simulated seconds of each run (s): case 2 settles in about 7."""


def lockstep(period: float = 1e-3, sample_period: float | None = None, delay: float = 0.0,
             serial_line: bool = False, speed_delay: float = 0.0, seed: int = 0,
             duration: float = DURATION,
             baud: int = 115200) -> tuple[float, list[tuple[float, float]]]:
    """
    One lockstep run of case 2.

    Returns (steady-state error m, [(commanded, reported joint torque N m) per cycle] through the
    serial line, else empty).

    :param period: the law's configured period (s).
    :param sample_period: how often the shoulder is read and the law steps (s; None: every
        ``period``), with the elapsed time as the law's dt, as ``fresh_samples_only`` does.
    :param delay: reading to command at the plant (s).
    :param serial_line: the shoulder through the drive cycle and the emulator.
    :param speed_delay: how much older GN's speed is than POS's position (s, the emulator's
        :class:`fmtej_sim.faulhaber_emulator.EmulatedRig`).
    """
    import serial
    from fmtej_controller.faulhaber import DriveCycle, FaulhaberClient, MotorModel, Reading
    from fmtej_controller.trajectories import PAPER_TRAJECTORIES
    from fmtej_sim.faulhaber_emulator import EmulatedRig, FaulhaberEmulator
    from fmtej_sim.plant import Plant

    sample_period = period if sample_period is None else sample_period
    law, params = case2_law(period)
    trajectory = PAPER_TRAJECTORIES['case2']()
    plant = Plant(params, list(Q0), seed=seed)
    every = max(1, int(round(sample_period / PLANT_DT)))
    lag = int(round(delay / PLANT_DT))
    errors, efforts = [], []
    emulator = FaulhaberEmulator(baud=baud).start() if serial_line else None
    try:
        if emulator is not None:
            rig = EmulatedRig(plant, emulator.drive, speed_delay)
            port = serial.serial_for_url(emulator.path, baudrate=baud, timeout=0.2)
            cycle = DriveCycle(FaulhaberClient(port), MotorModel(continuous_current=3.5),
                               joint_offset=Q0[0], pipeline=True)
            cycle.configure()
            cycle.enable()
        tau, pending = 0.0, []
        reading: Reading | None = None
        for k in range(int(round(duration / PLANT_DT))):
            t = k * PLANT_DT
            if k % every == 0:
                q, qd = plant.measure()
                if serial_line:
                    reading = cycle.read()
                    q[0], qd[0] = reading.position, reading.velocity
                    efforts.append((tau, reading.effort))
                out = law.compute(q, qd, trajectory.sample(t), dt=every * PLANT_DT)
                errors.append((t, out.x_des[0] - out.x[0]))
                pending.append((k + lag, out.tau[0], reading))
            while pending and pending[0][0] <= k:
                _, tau, at = pending.pop(0)
                if at is not None:
                    cycle.send(tau, at.motor_rpm)
            if serial_line:
                rig.step(PLANT_DT)
            else:
                plant.step([tau], PLANT_DT)
        if emulator is not None:
            cycle.disable()
            if emulator.drive.enabled:
                raise RuntimeError('the emulated drive is still enabled after DI')
            port.close()
    finally:
        if emulator is not None:
            emulator.stop()
    e = np.array(errors)
    return float(np.mean(np.abs(e[e[:, 0] >= duration - 2.0, 1]))), efforts


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog='fmtej-study-drive', description=__doc__.strip().split(
        '\n\n')[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seeds', type=int, default=6, help='plant noise seeds per line')
    parser.add_argument('--sample-hz', type=float, default=100.0,
                        help='drive cycle rate: shoulder readings and law steps (Hz)')
    parser.add_argument('--delay-ms', type=float, nargs='+', default=[0.0, 3.0],
                        help='reading-to-command delays (ms)')
    parser.add_argument('--speed-delay-ms', type=float, nargs='+', default=[0.0, 1.0],
                        help='GN older than POS by (ms), serial lines only')
    parser.add_argument('--no-direct', action='store_true', help='serial lines only')
    args = parser.parse_args(argv)
    configs = []
    for delay in args.delay_ms:
        if not args.no_direct:
            configs.append((f'direct, delay {delay:g} ms', delay, False, 0.0))
        for lag in args.speed_delay_ms:
            configs.append((f'serial, delay {delay:g} ms, GN {lag:g} ms older', delay, True,
                            lag))
    print(f'case 2, rig preset, the law stepped on each {args.sample_hz:g} Hz shoulder '
          f'reading; steady-state error (mm) per seed, and their mean')
    enable_progress()
    with progress_bar(len(configs) * args.seeds * DURATION, 'fmtej-study-drive') as tick:
        for label, delay, serial_line, lag in configs:
            values = []
            for seed in range(args.seeds):
                values.append(1e3 * lockstep(sample_period=1.0 / args.sample_hz,
                                             delay=delay * 1e-3, serial_line=serial_line,
                                             speed_delay=lag * 1e-3, seed=seed)[0])
                if tick is not None:
                    tick(DURATION)
            print(f'{label:36s} ' + ' '.join(f'{v:.3f}' for v in values)
                  + f'  mean {np.mean(values):.3f}', flush=True)


if __name__ == '__main__':
    main()
