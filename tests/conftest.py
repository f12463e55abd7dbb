"""Test-session checks shared by every test file.

The tests import the fmtej packages from the colcon-built workspace (ros2_ws/install), with the
environment of scripts/env.sh. `bash scripts/test.sh` provides both; this file stops a session
started any other way with a message that says so, instead of a wall of import errors.
"""

import importlib.util
import os
from pathlib import Path
import shutil
import tempfile

import pytest

REPO = Path(__file__).resolve().parents[1]
INSTALL = REPO / 'ros2_ws' / 'install'


def pytest_configure(config):
    """A private ROS_HOME for the session (and every process it starts): no test reads a
    user's files there (the drive's shoulder home, $ROS_HOME/fmtej) or leaves logs in ~/.ros."""
    os.environ['ROS_HOME'] = config._fmtej_ros_home = tempfile.mkdtemp(
        prefix='fmtej-test-ros-home-')


def pytest_unconfigure(config):
    shutil.rmtree(getattr(config, '_fmtej_ros_home', ''), ignore_errors=True)


def pytest_sessionstart(session):
    """Exit early, with the fix, when the built workspace is not on the path."""
    spec = importlib.util.find_spec('fmtej_controller')
    if spec is None or not (INSTALL / 'setup.bash').is_file():
        pytest.exit(
            'the fmtej workspace is not built or not on the path: run the tests with '
            '`bash scripts/test.sh` (it bootstraps .venv, runs colcon build and sources '
            'scripts/env.sh), or run `bash scripts/bootstrap.sh` and `source scripts/env.sh` '
            'first.', returncode=4)


def pytest_report_header(config):
    spec = importlib.util.find_spec('fmtej_controller')
    isolation = os.environ.get('FMTEJ_ISOLATION', 'none (not run through scripts/isolate.sh)')
    return [f'fmtej: fmtej_controller from {spec.origin if spec else "nowhere"}',
            f'fmtej: ROS network isolation: {isolation}, ROS_AUTOMATIC_DISCOVERY_RANGE='
            f'{os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "(unset)")}']
