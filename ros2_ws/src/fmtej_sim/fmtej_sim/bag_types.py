"""
The message types the fmtej bags hold, for rosbags (pure of rclpy).

rosbags knows the standard ROS 2 Jazzy types; ``fmtej_interfaces`` (the controller's
``ControllerState``) is the project's own, read here from its installed .msg files so that the
recorder can write it and ``fmtej-bag-recover`` copy it. (A reader needs nothing: the bag
stores each type's definition.)
"""

import functools
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

OWN_PACKAGES = ('fmtej_interfaces',)


@functools.lru_cache(maxsize=None)
def fmtej_typestore() -> Any:
    """Return the Jazzy typestore with every message of :data:`OWN_PACKAGES` that is installed."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for package in OWN_PACKAGES:
        try:
            share = Path(get_package_share_directory(package))
        except PackageNotFoundError:
            continue
        for path in sorted((share / 'msg').glob('*.msg')):
            types.update(get_types_from_msg(path.read_text(), f'{package}/msg/{path.stem}'))
    store.register(types)
    return store
