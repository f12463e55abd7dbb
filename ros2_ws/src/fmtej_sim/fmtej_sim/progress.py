"""
Progress of long runs on stderr (tqdm): simulated seconds, elapsed time and ETA.

The commands that run closed loops for minutes (``fmtej-experiment``, ``fmtej-reproduce``,
``fmtej-study-loop``, ``fmtej-study-drive``, ``fmtej-graph``) call :func:`enable`; the library
functions stay silent otherwise (tests, notebooks). Each closed loop gets a bar of its own
simulated seconds (``fmtej case2: 12.0/30.0 sim s [00:03<00:04, 3.4 sim s/s]``), which tqdm
draws in place and which leaves no line behind when done. Only on a terminal: a log file or a
pipe (CI, a test reading stderr) gets nothing. ``FMTEJ_PROGRESS=0`` switches it off.
"""

from collections.abc import Callable, Iterator
import contextlib
import os
import sys

from tqdm import tqdm

_ENABLED = False


def enable(on: bool = True) -> None:
    """Show progress bars from now on (unless ``FMTEJ_PROGRESS=0``)."""
    global _ENABLED
    _ENABLED = bool(on) and os.environ.get('FMTEJ_PROGRESS', '1') != '0'


def enabled() -> bool:
    """Return whether bars are shown."""
    return _ENABLED


def _terminal() -> bool:
    return sys.stderr.isatty()


@contextlib.contextmanager
def bar(total_s: float, desc: str) -> Iterator[Callable[[float], None] | None]:
    """
    Yield a function that advances a bar by simulated seconds, or None when disabled.

    The bar redraws at most ten times a second.
    """
    if not (_ENABLED and _terminal()):
        yield None
        return
    with tqdm(total=round(float(total_s), 3), desc=desc, unit='sim s', leave=False,
              file=sys.stderr, mininterval=0.1,
              bar_format='{desc}: {n:.1f}/{total:.1f} sim s {percentage:3.0f}%|{bar}| '
                         '[{elapsed}<{remaining}, {rate_fmt}]') as meter:
        yield meter.update
