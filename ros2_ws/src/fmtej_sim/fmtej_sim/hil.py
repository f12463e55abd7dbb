"""
The hardware-in-the-loop graph over an emulated serial line: its nodes and their arguments.

controller_node -> drive_node -> pty (115200 baud byte timing) -> emulated MCDC -> motor model
-> plant (rig_emulator_node), on paper case 2 with the rig's controller, and its direct
counterpart (plant_node + controller_node on the same rig preset). One place for the graph's
settings, used by ``tests/test_hil.py`` and ``fmtej-bench-cpu``; starting the nodes is
:func:`fmtej_sim.graph.start_node`'s, driving the drive's lifecycle the caller's.
"""

from collections.abc import Mapping, Sequence
import subprocess
from typing import Any, IO

from fmtej_sim.drive_study import FILTER_HZ, Q0
from fmtej_sim.graph import arm_arguments, start_node
from fmtej_sim.presets import build_plant, preset_dict

CONTROL_RATE_HZ = 1000.0
"""The controller's timer rate (Hz) in both loops: a fresh shoulder sample is taken up one
timer period after it arrives (the timer is armed by the sample: docs/graph.md)."""

DRIVE_RATE_HZ = 100.0
"""The drive's cycle (Hz): the default (150 asked ran at 120 Hz, no better)."""


def _q0() -> str:
    return f'initial_q:=[{Q0[0]},{Q0[1]}]'


def controller_arguments(rate_hz: float = CONTROL_RATE_HZ) -> list[str]:
    """Return the controller node's arguments: the rig's controller on case 2, the rig's arm."""
    # fmtej_rig (the node's default): the literal law's chatter through the drive's 100 Hz
    # cycle (docs/control-laws.md) made the HIL comparison a coin toss.
    return ['-p', f'control_rate_hz:={rate_hz}', '-p', f'filter_cutoff_hz:={FILTER_HZ}',
            '-p', 'controller:=fmtej_rig', '-p', 'trajectory:=case2',
            *arm_arguments(build_plant(preset_dict('rig')).arm)]


def direct_plant_arguments() -> list[str]:
    """
    Return the direct loop's real-time plant's arguments.

    The rig's encoder at the drive's cycle, the camera at its rate and latency, as the rig
    emulator publishes them.
    """
    return ['-p', 'preset:=rig', '-p', 'sim_time:=false', '-p', _q0(),
            '-p', "plant_overrides:='{loop: ideal, shoulder_rate_hz: %g, elbow_rate_hz: %g, "
            "elbow_latency_s: %g}'" % (DRIVE_RATE_HZ, *camera_timing())]


def camera_timing() -> tuple[float, float]:
    """Return (rate Hz, latency s) of the rig preset's camera: the elbow of both loops."""
    params = build_plant(preset_dict('rig'))
    return params.elbow_rate_hz, params.elbow_latency_s


def emulator_arguments(link: str) -> list[str]:
    """Return the rig emulator's arguments, its pty linked at ``link``."""
    return ['-p', 'preset:=rig', '-p', _q0(), '-p', f'link_path:={link}', '-p', 'baud:=115200']


def drive_arguments(link: str, reply_timeout_s: float = 0.2) -> list[str]:
    """Return the drive node's arguments on the emulator's pty ``link``."""
    return ['-p', f'port:={link}', '-p', 'baud:=115200', '-p', f'rate_hz:={DRIVE_RATE_HZ}',
            '-p', f'joint_offset_rad:={Q0[0]}', '-p', 'send_on_command:=true',
            # one write for the cycle's three queries: 2.4 ms instead of 4.2 ms from the
            # position reading to the published joint_states (docs/drive.md)
            '-p', 'pipeline_queries:=true',
            # A loaded machine stalls processes for tens of ms: a longer reply timeout than
            # the 50 ms default keeps that from reading as a dead drive.
            '-p', f'reply_timeout_s:={reply_timeout_s}',
            # LCC = LPC: the direct loop's plant has no thermal current limit either (the
            # rig's would cut the law's chattering torque to 0.2 N m: docs/drive.md).
            '-p', 'continuous_current_a:=3.5']


def start(name: str, link: str = '', prefix: Sequence[str] = (),
          stdout: int | IO[Any] | None = subprocess.PIPE,
          env: Mapping[str, str] | None = None) -> subprocess.Popen[str]:
    """
    Start one node of the graphs.

    ``name``: ``controller``, ``plant`` (the direct loop's), ``rig`` (the emulator) or
    ``drive``; ``link``: the pty's path (rig and drive).
    """
    nodes = {'controller': ('fmtej_controller', 'controller_node', controller_arguments),
             'plant': ('fmtej_sim', 'plant_node', direct_plant_arguments),
             'rig': ('fmtej_sim', 'rig_emulator_node', lambda: emulator_arguments(link)),
             'drive': ('fmtej_controller', 'drive_node', lambda: drive_arguments(link))}
    package, executable, arguments = nodes[name]
    return start_node(package, executable, arguments(), stdout, env, prefix)
