"""package.xml against the imports the code makes, and the Dockerfile against package.xml.

rosdep installs what package.xml declares, so a module the code imports but no package.xml
declares breaks the rig's build (docker/Dockerfile, an apt install), and a declared key nothing
uses is dead weight. Every key used here exists in ros/rosdistro's rosdep files for Jazzy
(checked there by hand; scikit-fuzzy has none, so the Dockerfile pip-installs exactly that,
with requirements.txt's pin).
"""

import ast
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ET

import pytest

from launched import launched_packages

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'
PACKAGES = sorted(p.parent.name for p in SRC.glob('*/package.xml'))

# Python modules -> their rosdep keys (ros/rosdistro rosdep/python.yaml).
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'tqdm': 'python3-tqdm',
               'cv2': 'python3-opencv',
               'serial': 'python3-serial', 'matplotlib': 'python3-matplotlib',
               'scipy': 'python3-scipy', 'networkx': 'python3-networkx',
               'rosbags': 'python3-rosbags-pip', 'pytest': 'python3-pytest',
               'sympy': 'python3-sympy'}
# No rosdep key: pip in docker/Dockerfile (module -> PyPI name).
PIP_ONLY = {'skfuzzy': 'scikit-fuzzy', 'distributed': 'distributed', 'cmaes': 'cmaes',
            'numba': 'numba', 'pyarrow': 'pyarrow'}
# ROS packages (rosdep key = package name) the code may import.
ROS_PACKAGES = {'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs',
                'std_srvs', 'lifecycle_msgs', 'rcl_interfaces', 'rosgraph_msgs',
                'builtin_interfaces', 'ament_index_python', 'launch', 'launch_ros', 'tf2_msgs',
                'ament_copyright', 'ament_flake8', 'ament_pep257', *PACKAGES}
# Declared but not imported, and why.
INDIRECT = {'python3-scipy': 'scikit-fuzzy imports it', 'python3-networkx':
            'scikit-fuzzy imports it', 'lifecycle_msgs': 'rclpy.lifecycle (the drive node)',
            'rosidl_default_runtime': 'the code an interface package generates'}


def imports(pkg, tests=False):
    """Top-level modules imported by the package's Python files (modules, launch files), or
    with ``tests`` by the files of its test/ folder (what `colcon test` runs: the linters)."""
    found = {}
    for path in sorted((SRC / pkg).rglob('*.py')):
        if path.name == 'setup.py' or (path.relative_to(SRC / pkg).parts[0] == 'test') != tests:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0
                     else [])
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names:
                    found.setdefault(top, path.relative_to(SRC))
    return found


def declared(pkg, *tags):
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    return {e.text.strip() for tag in tags for e in root.findall(tag)}


def _undeclared(pkg, modules, deps, skip=()):
    """'key (where)' of each imported module whose rosdep key is not among ``deps``; a module
    with no key known here fails at once, naming where it is imported."""
    missing = []
    for module, where in modules.items():
        if module == pkg or module in skip:
            continue
        key = ROSDEP_KEYS.get(module, module if module in ROS_PACKAGES else None)
        assert key is not None, f'{where} imports {module}: add its rosdep key to this test'
        if key not in deps:
            missing.append(f'{key} ({where})')
    return missing


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_import_is_declared_for_rosdep(pkg):
    missing = _undeclared(pkg, imports(pkg), declared(pkg, 'exec_depend', 'depend'),
                          skip=set(PIP_ONLY))
    assert not missing, f'{pkg}/package.xml lacks <exec_depend> for: {missing}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_test_import_is_declared_as_a_test_dependency(pkg):
    """rosdep installs <test_depend> too: what the package's test/ files import (pytest, the
    ament linters) is declared there, so `colcon test` runs on the rig after rosdep."""
    missing = _undeclared(pkg, imports(pkg, tests=True),
                          declared(pkg, 'test_depend', 'exec_depend', 'depend'))
    assert not missing, f'{pkg}/package.xml lacks <test_depend> for: {missing}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_declared_dependency_is_used(pkg):
    # Used: imported, or started or read by a launch file (the bringup package's only use).
    used = {ROSDEP_KEYS.get(m, m) for m in imports(pkg)} | set(launched_packages(SRC / pkg))
    unused = declared(pkg, 'exec_depend') - used - set(INDIRECT)
    assert not unused, f'{pkg}/package.xml declares {sorted(unused)}, imported nowhere'


def test_no_package_imports_one_that_depends_on_it():
    for pkg in PACKAGES:
        for other in set(imports(pkg)) & set(PACKAGES) - {pkg}:
            assert pkg not in declared(other, 'exec_depend'), (
                f'{pkg} imports {other}, which depends on {pkg}: a cycle rosdep and colcon '
                'cannot order')


def test_dockerfile_installs_by_rosdep_and_pip_only_what_has_no_key():
    text = (REPO / 'docker' / 'Dockerfile').read_text()
    assert text.splitlines()[[i for i, line in enumerate(text.splitlines())
                              if line.startswith('FROM')][0]] == 'FROM ros:jazzy'
    assert re.search(r'rosdep install --from-paths src --ignore-src -y', text)
    pins = {}
    for line in (REPO / 'requirements.txt').read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if '==' in line:
            name, version = line.split('==')
            pins[name.strip().lower()] = version.strip()
    pip_lines = [line for line in text.replace('\\\n', ' ').splitlines()
                 if 'pip3 install' in line and line.lstrip().startswith('RUN')]
    installed = {}
    for line in pip_lines:
        for spec in re.findall(r'([A-Za-z0-9_.-]+)==([0-9][^\s]*)', line):
            installed[spec[0].lower()] = spec[1]
    used_pip = {PIP_ONLY[m] for pkg in PACKAGES for m in imports(pkg) if m in PIP_ONLY}
    assert set(installed) == used_pip, (installed, used_pip)
    for name, version in installed.items():
        assert pins[name] == version, f'Dockerfile pins {name}=={version}, ' \
            f'requirements.txt {pins[name]}'
    # And the image builds the workspace and runs what it is given.
    assert 'colcon build' in text and 'ENTRYPOINT' in text


def test_dockerfile_gives_rosdep_the_pip_its_pip_keys_need():
    """rosdep installs a `-pip` key with pip: ros:jazzy has none, and Ubuntu 24.04 refuses a
    system-wide pip install without PIP_BREAK_SYSTEM_PACKAGES (issue #15, item 1)."""
    pip_keys = {d for pkg in PACKAGES
                for d in declared(pkg, 'exec_depend', 'depend', 'test_depend', 'build_depend')
                if d.endswith('-pip')}
    assert pip_keys, 'no -pip key declared: this check would check nothing'
    text = (REPO / 'docker' / 'Dockerfile').read_text().replace('\\\n', ' ')
    env = ' '.join(line for line in text.splitlines() if line.startswith('ENV '))
    assert re.search(r'\bPIP_BREAK_SYSTEM_PACKAGES=1\b', env), env
    runs = [line for line in text.splitlines() if line.startswith('RUN ')]
    rosdep = next(i for i, line in enumerate(runs) if 'rosdep install' in line)
    before = ' '.join(runs[:rosdep + 1])
    assert re.search(r'apt-get install [^&]*\bpython3-pip\b', before), \
        'python3-pip is not installed before rosdep install'
    assert before.index('python3-pip') < before.index('rosdep install')
