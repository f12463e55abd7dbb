"""The ``main()`` of every fmtej node: init, spin, clean shutdown (demos' Jazzy idiom).

Every node started this way has a read-only ``executor`` parameter choosing what spins it:
``single_threaded`` (the default), ``multi_threaded`` or ``events``
(``rclpy.experimental.EventsExecutor``). ``fmtej-bench-graph`` measures which holds the
control rate; the events executor does not run timers on sim time (measured: a sim-time
timer under it never fired), so it is refused with ``use_sim_time``.
"""

import sys

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)

EXECUTORS = ('single_threaded', 'multi_threaded', 'events')


def make_executor(name, use_sim_time=False):
    """The executor called ``name`` (one of :data:`EXECUTORS`)."""
    if name == 'single_threaded':
        return SingleThreadedExecutor()
    if name == 'multi_threaded':
        return MultiThreadedExecutor()
    if name == 'events':
        if use_sim_time:
            raise ValueError('executor:=events does not fire timers on sim time: use '
                             'single_threaded with use_sim_time')
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    raise ValueError(f'executor must be one of {", ".join(EXECUTORS)}, got {name!r}')


def run_node(node_class, args=None):
    """Create ``node_class()``, spin it until Ctrl-C or shutdown, then destroy and shut down.

    A ``ValueError`` from the node's configuration (a bad parameter) ends the process with
    status 2 and its message, not a traceback.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = node_class()
        if not node.has_parameter('executor'):
            node.declare_parameter('executor', 'single_threaded', ParameterDescriptor(
                read_only=True, description='what spins the node: ' + ', '.join(EXECUTORS)))
        executor = make_executor(node.get_parameter('executor').value,
                                 node.get_parameter('use_sim_time').value)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f'{node_class.__name__}: {exc}', file=sys.stderr)
        raise SystemExit(2)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
