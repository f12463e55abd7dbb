"""
What a bag held when the recorder closed it, to tell a damaged bag from a short run (pure).

Neither the MCAP files the rosbags writer makes (their chunks carry no checksum) nor sqlite3
notice bytes overwritten inside a message, and a damaged MCAP chunk may just be skipped: a bag
with 4 KB overwritten in the middle was analysed with 240 of 767 samples gone, reporting the
metadata's counts (issue #15, item 5). So the recorder writes, beside metadata.yaml,
:data:`INTEGRITY_FILE`: per topic the number of messages and the sum of their CRC-32s (of the
wire bytes, so independent of the order they are read back in). ``fmtej-analyze`` recomputes
both for every topic it reads and refuses a bag that does not match, naming the topic.
"""

import json
from pathlib import Path
import zlib

INTEGRITY_FILE = 'fmtej_integrity.json'
INTEGRITY_VERSION = 1


class Digest:
    """The count and the CRC-32 sum of one topic's messages."""

    def __init__(self) -> None:
        self.count = 0
        self.crc_sum = 0

    def add(self, data: bytes | bytearray | memoryview) -> None:
        self.count += 1
        self.crc_sum += zlib.crc32(data)

    def as_dict(self) -> dict[str, int]:
        return {'count': self.count, 'crc32_sum': self.crc_sum}


def write_integrity(folder: str | Path, digests: dict[str, Digest]) -> Path:
    """Write :data:`INTEGRITY_FILE` into the bag ``folder``; returns its path."""
    path = Path(folder) / INTEGRITY_FILE
    path.write_text(json.dumps({'version': INTEGRITY_VERSION,
                                'topics': {t: d.as_dict() for t, d in digests.items()}},
                               indent=1) + '\n')
    return path


def read_integrity(folder: str | Path) -> dict[str, dict[str, int]] | None:
    """
    Return {topic: {count, crc32_sum}} recorded for the bag ``folder``, or None without the file.

    The file is missing for a bag ``ros2 bag record`` wrote, or one whose recorder was killed.
    """
    path = Path(folder) / INTEGRITY_FILE
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
        return {str(t): {'count': int(v['count']), 'crc32_sum': int(v['crc32_sum'])}
                for t, v in record['topics'].items()}
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f'{path}: not a readable integrity record ({exc})') from None


def mismatches(recorded: dict[str, dict[str, int]], read: dict[str, Digest]) -> dict[str, str]:
    """
    Return {topic: what is wrong} for each topic of ``read`` that differs from ``recorded``.

    A topic differs when its messages differ from what was ``recorded``: fewer or more of them, or
    the same number with other bytes.
    """
    problems = {}
    for topic, digest in read.items():
        want = recorded.get(topic)
        if want is None:
            continue
        if digest.count != want['count']:
            problems[topic] = (f'{topic}: {digest.count} of the {want["count"]} messages '
                               'recorded are readable')
        elif digest.crc_sum != want['crc32_sum']:
            problems[topic] = (f'{topic}: all {digest.count} messages are there, but their '
                               'bytes differ from those recorded')
    return problems
