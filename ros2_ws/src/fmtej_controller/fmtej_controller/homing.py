"""
Shoulder homing (pure, no ROS; issue #15): where the encoder's zero is, kept across restarts.

The MCDC counts encoder positions from its power-up, so the joint angle is
``offset + counts -> angle``, and the offset must be found again whenever the drive was
powered off. Two references, chosen by the drive node's ``home_source``:

- ``vision``: the camera's view of the shoulder link (``shoulder_vision`` on
  ``vision/joint_states``). :func:`vision_reference` takes the mean of the newest samples only
  when there are enough of them, they are recent, and the arm stands still (their spread is
  small): a moving arm or a camera latency would otherwise bias the zero.
- ``mechanical``: the arm rests at a stated mechanical reference (a stop, a pin) whose joint
  angle is ``home_reference_rad``.

:func:`home_offset` turns the reference into the offset, and a :class:`HomeRecord` is written
to a YAML file (:func:`save_home`, atomically) that the drive node reads at each configure
(:func:`load_home`): the home survives restarts of the drive node. It does not survive a power
cycle of the MCDC (the count starts at 0 again), which no file can detect: the drive node
compares the encoder with the camera's shoulder whenever both are fresh and the arm is still
(:func:`home_mismatch`) and warns on /diagnostics when they differ.
"""

from dataclasses import asdict, dataclass
import datetime
import math
import os
from pathlib import Path
from typing import Sequence

from fmtej_controller.parameters import ros_home
import yaml

HOME_SOURCES = ('vision', 'mechanical')
"""What ``~/home`` takes the shoulder's angle from (the ``home_source`` parameter)."""


class HomingError(ValueError):
    """A home that cannot be set or read; the message says what to do."""


@dataclass(frozen=True)
class HomeRecord:
    """
    A homing's result, as stored in the home file.

    :param offset_rad: joint angle at encoder position 0 (rad): what ``joint_offset_rad`` is.
    :param source: 'vision' or 'mechanical'.
    :param reference_rad: the shoulder angle the reference gave at homing (rad).
    :param homed_at: when (ISO 8601, UTC).
    """

    offset_rad: float
    source: str
    reference_rad: float
    homed_at: str


def default_home_file() -> Path:
    """
    Return the default home file, ``$ROS_HOME/fmtej/shoulder_home.yaml``.

    ``ROS_HOME`` defaults to ``~/.ros``, as ROS 2's own logs do.
    """
    return ros_home() / 'fmtej' / 'shoulder_home.yaml'


def home_offset(reference_rad: float, angle_without_offset_rad: float) -> float:
    """
    Return the offset (rad) that makes the encoder's angle read ``reference_rad``.

    The encoder's angle is ``angle_without_offset_rad`` (counts to joint angle, no offset).
    """
    if not (math.isfinite(reference_rad) and math.isfinite(angle_without_offset_rad)):
        raise HomingError(f'cannot home on a non-finite angle (reference {reference_rad}, '
                          f'encoder {angle_without_offset_rad})')
    return reference_rad - angle_without_offset_rad


def vision_reference(samples: Sequence[tuple[float, float]], now: float, *,
                     window_s: float = 0.5, min_samples: int = 5,
                     still_rad: float = 0.005) -> float:
    """
    Return the shoulder angle (rad) the camera sees.

    It comes from its samples ``(receive time s, angle rad)``: the mean of those of the last
    ``window_s`` before ``now``. Raises :class:`HomingError` when fewer than ``min_samples`` are
    that recent or their spread (max - min) exceeds ``still_rad`` (the arm moves, or the detection
    is noisy).
    """
    recent = [angle for t, angle in samples
              if now - window_s <= t <= now and math.isfinite(angle)]
    if len(recent) < min_samples:
        raise HomingError(
            f'homing from vision needs {min_samples} camera samples of the shoulder in the '
            f'last {window_s:g} s, got {len(recent)}: is the vision node running and does it '
            'see the shoulder link (shoulder_vision on vision/joint_states)?')
    spread = max(recent) - min(recent)
    if spread > still_rad:
        raise HomingError(
            f"the camera's shoulder angle moved by {spread:.4f} rad in the last "
            f'{window_s:g} s (at most {still_rad:g} allowed): let the arm come to rest, then '
            'home again')
    return sum(recent) / len(recent)


def home_mismatch(encoder_rad: float, vision_rad: float, tolerance_rad: float) -> str | None:
    """
    Return why the encoder's shoulder angle disagrees with the camera's.

    None when within ``tolerance_rad``; after a power cycle of the drive, the stored home is wrong.
    """
    gap = encoder_rad - vision_rad
    if abs(gap) <= tolerance_rad:
        return None
    return (f"the encoder's shoulder ({encoder_rad:.3f} rad) differs from the camera's "
            f'({vision_rad:.3f} rad) by {gap:+.3f} rad: was the drive power-cycled? home '
            'again with ~/home')


def new_record(offset_rad: float, source: str, reference_rad: float,
               when: datetime.datetime | None = None) -> HomeRecord:
    """Return a :class:`HomeRecord` stamped ``when`` (now, UTC, by default)."""
    if source not in HOME_SOURCES:
        raise HomingError(f'home_source must be one of {HOME_SOURCES}, got {source!r}')
    when = when or datetime.datetime.now(datetime.timezone.utc)
    return HomeRecord(float(offset_rad), source, float(reference_rad),
                      when.isoformat(timespec='seconds'))


def save_home(path: Path, record: HomeRecord) -> None:
    """
    Write ``record`` to ``path`` atomically.

    A crash leaves the old file or the new one, never half of one; the folder is made when missing.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + '.tmp')
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write("# fmtej shoulder home, written by the drive node's ~/home service; "
                    'valid while the drive stays powered\n')
            yaml.safe_dump(asdict(record), f, sort_keys=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise HomingError(f'cannot write the home file {str(path)!r}: {exc.strerror or exc}; '
                          'set home_file to a writable path') from exc


def load_home(path: Path) -> HomeRecord | None:
    """
    Return the record in ``path``, None when there is no such file.

    A file that exists but does
    not hold a record raises :class:`HomingError` (a damaged home must not read as 0).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise HomingError(f'cannot read the home file {str(path)!r}: {exc}') from exc
    try:
        data = yaml.safe_load(text)
        record = HomeRecord(offset_rad=float(data['offset_rad']), source=str(data['source']),
                            reference_rad=float(data['reference_rad']),
                            homed_at=str(data['homed_at']))
    except (yaml.YAMLError, TypeError, KeyError, ValueError) as exc:
        raise HomingError(f'the home file {str(path)!r} is damaged ({exc!r}): delete it and '
                          'home again with ~/home') from exc
    if not math.isfinite(record.offset_rad):
        raise HomingError(f'the home file {str(path)!r} holds offset_rad '
                          f'{record.offset_rad}: delete it and home again with ~/home')
    return record
