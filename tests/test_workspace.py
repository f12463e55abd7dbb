"""The workspace itself: packaging, the colcon-installed result, the environment it runs in.

What `colcon build` and `ros2 run` rely on is checked against the installed workspace
(ros2_ws/install), not the sources: every console script declared in a setup.py must resolve
to an importable function there and exist as install/<pkg>/lib/<pkg>/<exe>. A script whose
module is not written yet fails here on purpose.
"""

import ast
import configparser
import contextlib
import functools
import importlib
import importlib.metadata
import importlib.util
import os
from pathlib import Path
import re
import runpy
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest
import setuptools
import yaml

from launched import launched_packages

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'
INSTALL = REPO / 'ros2_ws' / 'install'
EXPECTED_PACKAGES = ('fmtej_bringup', 'fmtej_controller', 'fmtej_interfaces', 'fmtej_sim',
                     'fmtej_vision')
PACKAGES = sorted(p.parent.name for p in SRC.glob('*/package.xml'))
PYTHON_PACKAGES = [pkg for pkg in PACKAGES if (SRC / pkg / 'setup.py').is_file()]
"""The ament_python packages; the others are ament_cmake interface packages (messages)."""
INTERFACE_PACKAGES = [pkg for pkg in PACKAGES if pkg not in PYTHON_PACKAGES]
CODE_PACKAGES = [pkg for pkg in PACKAGES if (SRC / pkg / pkg / '__init__.py').is_file()]
"""Packages with a Python package (and nodes); fmtej_bringup holds launch files only."""
LINT_TESTS = ('test_copyright.py', 'test_flake8.py', 'test_pep257.py')
"""The lint tests `ros2 pkg create --build-type ament_python` puts in a package's test/."""
LINT_CLEAN = tuple(PYTHON_PACKAGES)
"""Packages whose `colcon test` (the lint tests) passes, held so by a test below. Add a package
here once ament_flake8 and ament_pep257 find nothing in it (issue #15 item 7)."""


@functools.cache
def setup_kwargs(pkg):
    """Run ros2_ws/src/<pkg>/setup.py as colcon does (from its folder) and return setup()'s
    keyword arguments, without building anything."""
    captured = {}

    def fake_setup(**kwargs):
        captured.update(kwargs)

    real_setup = setuptools.setup
    setuptools.setup = fake_setup
    try:
        with contextlib.chdir(SRC / pkg):
            runpy.run_path('setup.py', run_name='__main__')
    finally:
        setuptools.setup = real_setup
    assert captured, f'{pkg}/setup.py did not call setup()'
    return captured


def console_scripts(pkg):
    """[(executable name, 'module:function')] declared in <pkg>/setup.py."""
    scripts = []
    for spec in setup_kwargs(pkg).get('entry_points', {}).get('console_scripts', []):
        name, _, target = (s.strip() for s in spec.partition('='))
        scripts.append((name, target))
    return scripts


def package_xml(pkg):
    return ET.parse(SRC / pkg / 'package.xml').getroot()


def depends(root, tag):
    return [e.text.strip() for e in root.findall(tag)]


SCRIPTS = [(pkg, name, target) for pkg in PYTHON_PACKAGES
           for name, target in console_scripts(pkg)]
CONFIGS = [(pkg, p.name) for pkg in PACKAGES
           for p in sorted((SRC / pkg / 'config').glob('*.yaml'))]
LAUNCHES = [(pkg, p.name) for pkg in PACKAGES
            for p in sorted((SRC / pkg / 'launch').glob('*.launch.py'))]


def test_expected_packages_present():
    assert set(EXPECTED_PACKAGES) <= set(PACKAGES)


def test_the_license_the_packages_declare_is_in_the_repository():
    text = (REPO / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert {package_xml(pkg).findtext('license') for pkg in PACKAGES} == {'Apache-2.0'}


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
def test_package_xml_is_format_3_and_matches_setup_py(pkg):
    root = package_xml(pkg)
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg
    kwargs = setup_kwargs(pkg)
    assert kwargs['name'] == pkg
    assert root.findtext('version') == kwargs['version']
    assert root.findtext('license') == kwargs['license'] == 'Apache-2.0'
    maintainer = root.find('maintainer')
    assert maintainer is not None and maintainer.get('email')
    assert maintainer.text.strip() == kwargs['maintainer']
    # The project's own name, and an address that says it is a placeholder (RFC 2606
    # .invalid, issue #15 item 7), the same in setup.py.
    assert maintainer.text.strip() == 'fmtej maintainers'
    assert maintainer.get('email') == kwargs['maintainer_email']
    assert maintainer.get('email').endswith('.invalid')
    assert root.findtext('export/build_type') == 'ament_python'
    for tag in ('depend', 'exec_depend', 'test_depend', 'build_depend'):
        deps = depends(root, tag)
        assert len(deps) == len(set(deps)), f'duplicate {tag} in {pkg}/package.xml'
    exec_deps = set(depends(root, 'exec_depend')) | set(depends(root, 'depend'))
    if pkg in CODE_PACKAGES:
        assert {'rclpy', 'python3-numpy'} <= exec_deps
        assert {'python3-pytest', 'python3-hypothesis'} <= set(depends(root, 'test_depend'))
    else:
        assert {'launch', 'launch_ros'} <= exec_deps and not setup_kwargs(pkg)['packages']


@pytest.mark.parametrize('pkg', INTERFACE_PACKAGES)
def test_interface_package_xml(pkg):
    root = package_xml(pkg)
    assert root.get('format') == '3' and root.findtext('name') == pkg
    assert root.findtext('license') == 'Apache-2.0'
    maintainer = root.find('maintainer')
    assert maintainer.text.strip() == 'fmtej maintainers'
    assert maintainer.get('email') == 'replace-with-your-lab@fmtej.invalid'
    assert root.findtext('export/build_type') == 'ament_cmake'
    assert root.findtext('member_of_group') == 'rosidl_interface_packages'
    assert {'ament_cmake', 'rosidl_default_generators'} <= set(depends(root, 'buildtool_depend'))
    assert 'rosidl_default_runtime' in depends(root, 'exec_depend')
    assert (SRC / pkg / 'CMakeLists.txt').is_file()


@pytest.mark.parametrize('pkg', INTERFACE_PACKAGES)
def test_interface_package_installed_its_messages(pkg):
    for msg in sorted((SRC / pkg / 'msg').glob('*.msg')):
        module = importlib.import_module(f'{pkg}.msg')
        assert Path(module.__file__).resolve().is_relative_to(INSTALL / pkg)
        assert hasattr(module, msg.stem), f'{pkg}.msg has no {msg.stem}'


@pytest.mark.parametrize('pkg', CODE_PACKAGES)
def test_code_package_has_the_ament_python_lint_tests(pkg):
    """As `ros2 pkg create --build-type ament_python` makes them: test/ with the lint tests,
    their <test_depend>s, and setup.py's tests_require (test/ itself is not installed)."""
    assert sorted(p.name for p in (SRC / pkg / 'test').glob('test_*.py')) >= list(LINT_TESTS)
    assert {'ament_copyright', 'ament_flake8', 'ament_pep257', 'python3-pytest'} <= set(
        depends(package_xml(pkg), 'test_depend'))
    kwargs = setup_kwargs(pkg)
    assert kwargs['tests_require'] == ['pytest']
    assert not [p for p in kwargs['packages'] if p.split('.')[0] == 'test']


def test_colcon_test_passes_for_the_lint_clean_packages(tmp_path):
    """`colcon test` runs the packages' test/ (ament_flake8, ament_pep257; ament_copyright
    skips where it is not installed) as on the rig; a finding fails this test and is listed."""
    ws = REPO / 'ros2_ws'
    results = tmp_path / 'test_results'
    cmd = ['colcon', '--log-base', str(tmp_path / 'log'), 'test', '--base-paths', 'src',
           '--build-base', 'build', '--install-base', 'install',
           '--test-result-base', str(results), '--packages-select', *LINT_CLEAN,
           '--return-code-on-test-failure', '--event-handlers', 'console_direct+',
           'desktop_notification-', 'status-']
    run = subprocess.run(cmd, cwd=ws, capture_output=True, text=True, timeout=300)
    output = run.stdout + run.stderr
    # The findings as ament_flake8 / ament_pep257 print them: ./path.py:line...
    findings = sorted(set(re.findall(r'\./[\w./-]+\.py:\d+[^\n]*', output)))
    assert run.returncode == 0, (
        f'colcon test failed ({run.returncode}) for {LINT_CLEAN}; {len(findings)} findings:\n'
        + '\n'.join(findings) + '\n--- output (last 60 lines) ---\n'
        + '\n'.join(output.splitlines()[-60:]))
    for pkg in LINT_CLEAN:
        suite = ET.parse(results / pkg / 'pytest.xml').getroot()
        suite = suite if suite.tag == 'testsuite' else suite.find('testsuite')
        counts = {k: int(suite.get(k)) for k in ('tests', 'failures', 'errors', 'skipped')}
        assert counts['failures'] == counts['errors'] == 0, (pkg, counts)
        ran = {case.get('classname').rsplit('.', 1)[-1] for case in suite.iter('testcase')
               if case.find('skipped') is None}
        assert {'test_flake8', 'test_pep257'} <= ran, (pkg, counts, ran)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_workspace_dependencies_exist(pkg):
    root = package_xml(pkg)
    internal = {d for d in depends(root, 'exec_depend') + depends(root, 'depend')
                if d.startswith('fmtej_')}
    assert internal <= set(PACKAGES)
    if pkg == 'fmtej_sim':
        assert 'fmtej_controller' in internal


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
def test_setup_py_installs_the_ament_layout(pkg):
    data_files = dict(setup_kwargs(pkg)['data_files'])
    assert data_files['share/ament_index/resource_index/packages'] == [f'resource/{pkg}']
    assert (SRC / pkg / 'resource' / pkg).is_file()
    assert data_files[f'share/{pkg}'] == ['package.xml']
    if pkg in CODE_PACKAGES:
        assert data_files[f'share/{pkg}/config'], f'{pkg} installs no config/*.yaml'
    assert data_files[f'share/{pkg}/launch'], f'{pkg} installs no launch/*.launch.py'
    cfg = configparser.ConfigParser()
    cfg.read(SRC / pkg / 'setup.cfg')
    assert cfg['develop']['script_dir'] == f'$base/lib/{pkg}'
    assert cfg['install']['install_scripts'] == f'$base/lib/{pkg}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_installed_in_the_ament_index(pkg):
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory(pkg))
    assert share == INSTALL / pkg / 'share' / pkg
    assert (share / 'package.xml').read_bytes() == (SRC / pkg / 'package.xml').read_bytes()


@pytest.mark.parametrize('pkg, name, target', SCRIPTS)
def test_console_script_resolves_in_installed_workspace(pkg, name, target):
    module_name, _, function_name = target.partition(':')
    module = importlib.import_module(module_name)
    assert Path(module.__file__).resolve().is_relative_to(INSTALL / pkg), (
        f'{module_name} imported from {module.__file__}, not from the installed workspace')
    assert callable(getattr(module, function_name)), f'{target} is not a function'


@pytest.mark.parametrize('pkg, name, target', SCRIPTS)
def test_console_script_installed_where_ros2_run_looks(pkg, name, target):
    exe = INSTALL / pkg / 'lib' / pkg / name
    assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing or not executable'
    shebang = exe.read_text().splitlines()[0]
    interpreter = shebang.removeprefix('#!').split()[0]
    assert os.access(interpreter, os.X_OK), f'{exe} runs {interpreter}, which does not exist'
    installed = {ep.name: ep.value
                 for ep in importlib.metadata.distribution(pkg).entry_points
                 if ep.group == 'console_scripts'}
    assert installed.get(name) == target, 'installed workspace is older than setup.py'


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
def test_no_stale_installed_executables(pkg):
    lib = INSTALL / pkg / 'lib' / pkg
    installed = sorted(p.name for p in lib.iterdir()) if lib.is_dir() else []
    assert installed == sorted(name for name, _ in console_scripts(pkg))


@pytest.mark.parametrize('pkg, filename', CONFIGS)
def test_config_yaml_is_keyed_by_node_name(pkg, filename):
    path = SRC / pkg / 'config' / filename
    doc = yaml.safe_load(path.read_text())
    assert isinstance(doc, dict) and doc, f'{path} is empty or not a mapping'
    for node, section in doc.items():
        assert isinstance(node, str) and re.fullmatch(r'[A-Za-z_/][A-Za-z0-9_/*]*', node)
        assert isinstance(section, dict) and list(section) == ['ros__parameters'], (
            f'{path}: {node} must hold exactly `ros__parameters:`')
        params = section['ros__parameters']
        assert isinstance(params, dict) and params
    installed = INSTALL / pkg / 'share' / pkg / 'config' / filename
    assert installed.read_bytes() == path.read_bytes()


@pytest.mark.parametrize('pkg', CODE_PACKAGES)
def test_every_node_package_has_config_and_launch(pkg):
    assert (pkg, f'{pkg}.yaml') in CONFIGS
    assert (pkg, f'{pkg}.launch.py') in LAUNCHES


def internal_uses(pkg):
    """{other fmtej package: why} that ``pkg`` uses: Python imports anywhere in its modules
    (lazy ones too) and the packages of the nodes its launch files start."""
    uses = {}
    for path in sorted((SRC / pkg).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            for name in names:
                top = name.split('.')[0]
                if top.startswith('fmtej_') and top != pkg:
                    uses.setdefault(top, f'{path.relative_to(SRC)} imports {name}')
    for other, why in launched_packages(SRC / pkg).items():
        if other.startswith('fmtej_') and other != pkg:
            uses.setdefault(other, why)
    return uses


def test_package_dependencies_are_declared_and_point_one_way():
    """Every package's use of another (an import, a node its launch file starts) is declared
    in its package.xml, and the declared graph has no cycle: colcon can order the build and
    the rig's packages need neither the simulator nor the launch package (issue #14)."""
    import networkx as nx
    graph = nx.DiGraph()
    for pkg in PACKAGES:
        graph.add_node(pkg)
        root = package_xml(pkg)
        declared = {d for d in depends(root, 'exec_depend') + depends(root, 'depend')
                    if d.startswith('fmtej_')}
        for other, why in internal_uses(pkg).items():
            assert other in declared, f'{pkg} uses {other} undeclared: {why}'
        graph.add_edges_from((pkg, other) for other in declared)
    assert nx.is_directed_acyclic_graph(graph), list(nx.simple_cycles(graph))
    # The rig's node packages do not pull in the simulator.
    for pkg in ('fmtej_controller', 'fmtej_vision'):
        assert 'fmtej_sim' not in nx.descendants(graph, pkg), pkg


@pytest.mark.parametrize('pkg, filename', LAUNCHES)
def test_launch_file_is_valid_and_installed(pkg, filename):
    path = SRC / pkg / 'launch' / filename
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    # It must import even where launch is missing (the wheel environment).
    namespace = runpy.run_path(str(path))
    if importlib.util.find_spec('launch') is not None:
        from launch import LaunchDescription

        assert isinstance(namespace['generate_launch_description'](), LaunchDescription)
    else:
        with pytest.raises(RuntimeError, match='launch'):
            namespace['generate_launch_description']()
    installed = INSTALL / pkg / 'share' / pkg / 'launch' / filename
    assert installed.read_bytes() == path.read_bytes()


def requirement_pins():
    pins = {}
    for line in (REPO / 'requirements.txt').read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            name, sep, version = line.partition('==')
            assert sep and version, f'requirements.txt: {line!r} is not pinned with =='
            pins[name.strip()] = version.strip()
    return pins


def test_requirements_are_pinned_and_installed():
    pins = requirement_pins()
    for direct in ('ros-jazzy-rclpy', 'ros-jazzy-common-interfaces', 'ros-jazzy-rmw-fastrtps-cpp',
                   'numpy', 'opencv-python-headless', 'scikit-fuzzy', 'scipy', 'networkx',
                   'pytest', 'hypothesis', 'colcon-common-extensions', 'pyserial'):
        assert direct in pins
    wrong = {name: (version, importlib.metadata.version(name))
             for name, version in pins.items() if importlib.metadata.version(name) != version}
    assert not wrong, f'installed versions differ from requirements.txt: {wrong}'


def network_interfaces():
    """Interfaces of this process's network namespace (/sys/class/net may show another's)."""
    lines = Path('/proc/net/dev').read_text().splitlines()[2:]
    return sorted(line.split(':', 1)[0].strip() for line in lines)


def test_ros_traffic_confined_to_loopback():
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    assert 'ROS_LOCALHOST_ONLY' not in os.environ
    assert 'ROS_STATIC_PEERS' not in os.environ
    can_unshare = (os.geteuid() == 0 and shutil.which('unshare') and shutil.which('ip')
                   and subprocess.run(['unshare', '-n', 'true'],
                                      stderr=subprocess.DEVNULL).returncode == 0)
    if can_unshare:
        assert os.environ.get('FMTEJ_ISOLATION') == 'netns'
        assert network_interfaces() == ['lo']
    else:
        assert os.environ.get('FMTEJ_ISOLATION') == 'localhost'


def test_rclpy_creates_a_node_with_fastrtps():
    import rclpy
    from rclpy.context import Context
    from rclpy.utilities import get_rmw_implementation_identifier

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('fmtej_workspace_check', context=context)
        try:
            assert node.get_fully_qualified_name() == '/fmtej_workspace_check'
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert get_rmw_implementation_identifier() == 'rmw_fastrtps_cpp'
