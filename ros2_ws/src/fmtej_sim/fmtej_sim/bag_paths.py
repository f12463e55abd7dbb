"""
Where a recording goes (pure, no ROS; issue #15, item 5).

A bag folder must be new: rosbag2 writers refuse an existing one, and the rig's compose file
starting the recorder again on a fixed ``bag_path`` ended it with status 2, the rig running on
unrecorded. So a path may carry ``{time}``, replaced by the start time as ``ros2 bag record``
names its default folders (``YYYY_MM_DD-HH_MM_SS``): each run gets a folder of its own, and a
second run in the same second gets ``_2``, ``_3``, ... A path without ``{time}`` is taken as
given and must not exist (the caller says so).
"""

from datetime import datetime
from pathlib import Path

TIME_FIELD = '{time}'
"""The placeholder of a bag path that each run fills with its start time."""

DEFAULT_BAG_PATH = 'fmtej_bag_' + TIME_FIELD
"""The recorder's bag folder when none is given: a new, timestamped one in the working folder."""

TIME_FORMAT = '%Y_%m_%d-%H_%M_%S'


def new_bag_path(template: str, now: datetime | None = None) -> str:
    """
    Return the bag folder for ``template``.

    ``{time}`` is filled with ``now`` (default: the local time now) and, when that folder exists
    already, the first free ``_2``, ``_3``, ... is put after it; a template without ``{time}`` is
    returned unchanged.
    """
    if TIME_FIELD not in template:
        return template
    stamp = (now if now is not None else datetime.now()).strftime(TIME_FORMAT)
    path = template.replace(TIME_FIELD, stamp)
    candidate, n = path, 1
    while Path(candidate).exists():
        n += 1
        candidate = f'{path}_{n}'
    return candidate
