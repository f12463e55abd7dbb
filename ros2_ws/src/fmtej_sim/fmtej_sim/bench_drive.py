"""
``fmtej-bench-drive``: the drive cycle's achieved rate and round trip against the baud bound.

Runs :class:`fmtej_controller.faulhaber.DriveCycle` (POS, GN, GRC, then U: what the drive node
does each cycle) as fast as it goes over the emulated motion controller on a pty
(:mod:`fmtej_sim.faulhaber_emulator`, byte timing of the baud rate, 0.2 ms drive latency by
default), for each baud rate, and prints the achieved cycle rate, the round trips and the bound
the baud rate sets: bytes on the wire per cycle x 10 bit / baud. No ROS involved.
"""

import argparse
import statistics
import sys
import time


class CountingPort:
    """A pyserial port that counts the bytes it writes and reads."""

    def __init__(self, port):
        self.port = port
        self.written = self.read = 0

    def write(self, data: bytes) -> int | None:
        self.written += len(data)
        return self.port.write(data)

    def read_until(self, expected: bytes) -> bytes:
        data = self.port.read_until(expected)
        self.read += len(data)
        return data

    def reset_input_buffer(self) -> None:
        self.port.reset_input_buffer()


def bench(baud: int, cycles: int, latency: float, pipeline: bool, read_current: bool,
          spin_motor: bool = True) -> dict[str, float]:
    import serial
    from fmtej_controller.faulhaber import DriveCycle, FaulhaberClient, MotorModel
    from fmtej_sim.faulhaber_emulator import FaulhaberEmulator

    with FaulhaberEmulator(baud=baud, answer_latency=latency) as emu:
        if spin_motor:
            # Typical reply lengths: a motor turning at 1500 rpm, 1.2 A, 6-digit positions.
            emu.drive.motor_rpm = -1500.0
            emu.drive.motor_angle = 2.0 * 3.141592653589793 * 300.0
            emu.drive.current = -1.234
        port = serial.serial_for_url(emu.path, baudrate=baud, timeout=0.5)
        counting = CountingPort(port)
        client = FaulhaberClient(counting)
        cycle = DriveCycle(client, MotorModel(), read_current=read_current, pipeline=pipeline)
        cycle.configure()
        cycle.enable()
        counting.written = counting.read = 0
        client.stats.take_rtts()
        durations = []
        for k in range(cycles):
            t0 = time.monotonic()
            reading = cycle.read()
            cycle.send(0.05 * (1 + k % 3), reading.motor_rpm)
            durations.append(time.monotonic() - t0)
        rtts = client.stats.take_rtts()
        per_cycle = (counting.written + counting.read) / cycles
        cycle.disable()
        port.close()
    bound = per_cycle * 10.0 / baud
    mean = statistics.fmean(durations)
    return {'baud': baud, 'bytes': per_cycle, 'bound_ms': bound * 1e3, 'cycle_ms': mean * 1e3,
            'cycle_p99_ms': sorted(durations)[int(0.99 * (len(durations) - 1))] * 1e3,
            'rate_hz': 1.0 / mean, 'bound_hz': 1.0 / bound,
            'rtt_ms': statistics.fmean(rtts) * 1e3, 'rtt_max_ms': max(rtts) * 1e3,
            'exchanges': len(rtts) / cycles}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='fmtej-bench-drive',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('--baud', type=int, nargs='+', default=[115200, 9600])
    parser.add_argument('--cycles', type=int, default=300,
                        help='cycles per baud rate (at 9600 baud one takes ~40 ms)')
    parser.add_argument('--latency', type=float, default=2e-4,
                        help='emulated drive answer latency (s)')
    parser.add_argument('--pipeline', action='store_true', help='pipelined queries')
    parser.add_argument('--no-current', action='store_true', help='skip GRC each cycle')
    args = parser.parse_args(argv)
    print(f'drive cycle = {"pipelined " if args.pipeline else ""}POS, GN'
          f'{"" if args.no_current else ", GRC"}, U over the emulated MCDC on a pty; '
          f'drive latency {args.latency * 1e3:g} ms')
    print(f'{"baud":>7} {"bytes/cycle":>11} {"bound ms":>9} {"cycle ms":>9} {"p99 ms":>7} '
          f'{"rate Hz":>8} {"bound Hz":>8} {"rtt ms":>7} {"rtt max":>8}')
    for baud in args.baud:
        r = bench(baud, max(10, args.cycles if baud >= 57600 else args.cycles // 3),
                  args.latency, args.pipeline, not args.no_current)
        print(f'{r["baud"]:>7} {r["bytes"]:>11.1f} {r["bound_ms"]:>9.3f} {r["cycle_ms"]:>9.3f} '
              f'{r["cycle_p99_ms"]:>7.3f} {r["rate_hz"]:>8.1f} {r["bound_hz"]:>8.1f} '
              f'{r["rtt_ms"]:>7.3f} {r["rtt_max_ms"]:>8.3f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
