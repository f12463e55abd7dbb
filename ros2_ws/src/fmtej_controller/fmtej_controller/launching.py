"""
What every fmtej launch file shares.

Launch's imports guarded, since the wheel environment has no launch or launch_ros (no PyPI wheels),
and a description made of declared arguments and a function that returns the nodes they choose
(``OpaqueFunction``, so the nodes can depend on the arguments' values). On a ROS 2 install this is
the launch API itself; without it a launch file still imports, and asking it for its description
says what to use instead.
"""

from collections.abc import Callable, Mapping
from typing import Any

try:
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
except ImportError:  # no launch / launch_ros wheels on PyPI
    LaunchDescription = None

NO_LAUNCH = ('launching needs the ROS 2 launch and launch_ros packages (ros-jazzy-launch-ros on '
             'Ubuntu); they have no PyPI wheels, so use a ROS 2 Jazzy install or the Docker '
             'image')


def require_launch(alternative: str = '') -> None:
    """Raise RuntimeError (:data:`NO_LAUNCH`, then ``alternative``) when launch is missing."""
    if LaunchDescription is None:
        raise RuntimeError(NO_LAUNCH + alternative)


def describe(arguments: Mapping[str, str], nodes: Callable[..., list[Any]],
             alternative: str = '') -> Any:
    """
    Return the LaunchDescription of ``arguments`` and ``nodes``.

    It declares ``arguments`` ({name: default}) and starts what ``nodes(context)`` returns; without
    launch, :func:`require_launch`'s error.
    """
    require_launch(alternative)
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=value) for name, value in arguments.items()]
        + [OpaqueFunction(function=nodes)])
