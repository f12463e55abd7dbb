"""
One joint state of the whole arm from its sources (pure, no ROS; issue #15, item 2).

On the rig the shoulder comes from the drive (``joint_states``) and the elbow from the camera
(``vision/joint_states``); robot_state_publisher needs both in one message to place every link.
:class:`JointMerge` keeps the newest sample of each joint and gives the arm's joint state once
every joint has one that is at most ``max_age_s`` old (the newest stamp is the message's).
"""

from dataclasses import dataclass
import math
from typing import Sequence


@dataclass(frozen=True)
class JointSample:
    """
    One joint's newest sample.

    Position (rad), velocity (rad/s), effort (N m; NaN when its source has none), its stamp (ns)
    and when it came (s, the merger's clock).
    """

    position: float
    velocity: float
    effort: float
    stamp_ns: int
    received: float


class JointMerge:
    """The newest sample of each of ``names`` (the arm's joints, in model order)."""

    def __init__(self, names: Sequence[str], max_age_s: float = 0.5) -> None:
        if not names or len(set(names)) != len(names):
            raise ValueError(f'joint names must be distinct and not empty, got {list(names)}')
        self.names = tuple(names)
        self.max_age_s = float(max_age_s)
        self.samples: dict[str, JointSample] = {}

    def store(self, names: Sequence[str], positions: Sequence[float],
              velocities: Sequence[float], efforts: Sequence[float], stamp_ns: int,
              now: float) -> None:
        """One joint message; names not in the arm are ignored (e.g. ``shoulder_vision``)."""
        for i, name in enumerate(names):
            if name not in self.names or i >= len(positions):
                continue
            self.samples[name] = JointSample(
                float(positions[i]),
                float(velocities[i]) if i < len(velocities) else math.nan,
                float(efforts[i]) if i < len(efforts) else math.nan, int(stamp_ns), now)

    def merged(self, now: float) -> tuple[list[JointSample], str]:
        """Return (the samples of every joint in order, '') or ([], why not)."""
        out = []
        for name in self.names:
            sample = self.samples.get(name)
            if sample is None:
                return [], f'no {name} sample yet'
            if now - sample.received > self.max_age_s:
                return [], f'the {name} sample is {now - sample.received:.2f} s old'
            out.append(sample)
        return out, ''
