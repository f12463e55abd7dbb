"""Real-time scheduling of the multi-process tests, as a rig runs its control loop.

The nodes of a real-time test run under SCHED_FIFO ``NODE_PRIORITY`` where this machine
allows it (root or CAP_SYS_NICE; ``RT_PREFIX`` is then ``chrt -f 10``, else empty and
``RT_WHY`` says why), as docs/rig.md runs the controller and the drive. The test's own probe,
which measures them, runs at ``PROBE_PRIORITY``, below them: at normal priority, on one core
beside a busy process, it was the probe that starved (965 of the drive's 2 000 joint_states
received while the drive published at 100 Hz).
"""

import contextlib
import os

from fmtej_sim.graph import realtime_prefix

NODE_PRIORITY = 10
PROBE_PRIORITY = 5
RT_PREFIX, RT_WHY = realtime_prefix(NODE_PRIORITY)
RT_PREFIX = RT_PREFIX or ()


@contextlib.contextmanager
def probe_priority():
    """This thread (and the threads and processes it starts) at SCHED_FIFO ``PROBE_PRIORITY``
    inside the block, where the nodes run under SCHED_FIFO."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    if RT_PREFIX:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PROBE_PRIORITY))
    try:
        yield
    finally:
        os.sched_setscheduler(0, *before)
