"""The YAML parameter files and the launch files against the nodes they configure.

A params file whose key the node does not declare is silently ignored by ROS, and a value of
the wrong type is refused only when the node starts: so each section of every installed
config/*.yaml is loaded into its node here (in-process, private context, ``--params-file``,
exactly as ``ros2 run ... --ros-args --params-file`` does) and every key must come out
declared, with the file's value. The launch files cannot run here (no launch wheel); their
nodes and files are checked by reading them.
"""

import ast
import importlib.util
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from fmtej_controller.controller_node import ControllerNode  # noqa: E402
from fmtej_controller.drive_node import DriveNode  # noqa: E402
from fmtej_sim.graph import arm_parameters  # noqa: E402
from fmtej_sim.plant_node import PlantNode  # noqa: E402
from fmtej_sim.presets import build_plant, preset_dict  # noqa: E402
from fmtej_sim.recorder_node import RecorderNode  # noqa: E402
from fmtej_vision.vision_node import VisionNode  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros2_ws' / 'src'
INSTALL = REPO / 'ros2_ws' / 'install'

NODES = {'fmtej_controller': ControllerNode, 'fmtej_plant': PlantNode,
         'fmtej_recorder': RecorderNode, 'fmtej_vision': VisionNode, 'fmtej_drive': DriveNode}


def node_sections():
    """[(package, file, node name)] of every installed config YAML section."""
    out = []
    for path in sorted(INSTALL.glob('*/share/*/config/*.yaml')):
        for node in yaml.safe_load(path.read_text()):
            out.append((path.parts[-3], path.name, node))
    return out


SECTIONS = node_sections()


def test_every_config_section_names_a_node_of_ours():
    assert SECTIONS, 'no installed config/*.yaml'
    unknown = [s for s in SECTIONS if s[2] not in NODES]
    assert not unknown, f'sections for nodes that do not exist: {unknown}'


@pytest.mark.parametrize('package, filename, node_name', SECTIONS)
def test_params_file_loads_into_its_node_with_every_key_declared(package, filename, node_name,
                                                                 tmp_path):
    path = INSTALL / package / 'share' / package / 'config' / filename
    values = yaml.safe_load(path.read_text())[node_name]['ros__parameters']
    context = Context()
    rclpy.init(context=context)
    overrides = [Parameter('bag_path', value=str(tmp_path / 'bag'))] \
        if node_name == 'fmtej_recorder' else []
    # The controller's default 1 kHz must load; the filter check needs the file's own rate.
    node = NODES[node_name](context=context, cli_args=['--ros-args', '--params-file', str(path)],
                            parameter_overrides=overrides)
    try:
        for key, value in values.items():
            assert node.has_parameter(key), f'{filename}: {node_name} does not declare {key!r}'
            got = node.get_parameter(key).value
            if isinstance(value, list):
                assert list(got) == value, (key, got, value)
            else:
                assert got == value, (key, got, value)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_table5_params_are_the_table5_preset():
    doc = yaml.safe_load((SRC / 'fmtej_sim' / 'config' / 'table5.yaml').read_text())
    assert doc['fmtej_plant']['ros__parameters']['preset'] == 'table5'
    arm = arm_parameters(build_plant(preset_dict('table5')).arm)
    params = doc['fmtej_controller']['ros__parameters']
    assert set(params) == set(arm)
    for key, value in arm.items():
        assert params[key] == pytest.approx(value, rel=1e-12), key


def launch_nodes(path):
    """[(package, executable)] of every ``Node(package=..., executable=...)`` in a file."""
    found = []
    for call in ast.walk(ast.parse(path.read_text())):
        if isinstance(call, ast.Call) and getattr(call.func, 'id', None) in ('Node',
                                                                         'LifecycleNode'):
            kw = {k.arg: k.value for k in call.keywords}
            assert all(isinstance(kw.get(k), ast.Constant) for k in ('package', 'executable')), (
                f'{path.name}: Node() needs literal package and executable')
            found.append((kw['package'].value, kw['executable'].value))
    return found


LAUNCH_FILES = sorted(SRC.glob('*/launch/*.launch.py'))


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=[p.name for p in LAUNCH_FILES])
def test_launch_file_starts_installed_nodes_with_installed_yaml(path):
    nodes = launch_nodes(path)
    assert nodes, f'{path.name} starts no node'
    for package, executable in nodes:
        if not (SRC / package).is_dir():
            continue   # a ROS package (robot_state_publisher): declared, test_packaging.py
        assert (INSTALL / package / 'lib' / package / executable).is_file(), (package, executable)
    text = path.read_text()
    for const in ast.walk(ast.parse(text)):
        if isinstance(const, ast.Constant) and isinstance(const.value, str) \
                and const.value.endswith('.yaml'):
            name = const.value.rsplit('/', 1)[-1]
            assert list(INSTALL.glob(f'*/share/*/config/{name}')), f'{path.name}: {name}?'


@pytest.mark.skipif(importlib.util.find_spec('launch') is not None,
                    reason='launch is installed: the files describe for real there')
@pytest.mark.parametrize('path', LAUNCH_FILES, ids=[p.name for p in LAUNCH_FILES])
def test_without_launch_a_launch_file_imports_and_says_what_to_use(path):
    # The wheel environment has no launch: each file must still import (its own imports and
    # fmtej_controller.launching's), and asking for its description says what to use instead.
    from fmtej_controller.launching import NO_LAUNCH
    spec = importlib.util.spec_from_file_location(path.stem.replace('.', '_'), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(RuntimeError) as refused:
        module.generate_launch_description()
    assert str(refused.value).startswith(NO_LAUNCH)


def test_the_rig_launch_puts_the_arm_on_tf():
    """robot_state_publisher, remapped to the merged joint states, with the URDF."""
    path = SRC / 'fmtej_bringup' / 'launch' / 'rig.launch.py'
    nodes = launch_nodes(path)
    assert ('robot_state_publisher', 'robot_state_publisher') in nodes
    assert ('fmtej_controller', 'joint_state_merger') in nodes
    text = path.read_text()
    assert "('joint_states', 'robot/joint_states')" in text
    assert "'robot_description': description" in text and 'fmtej_arm.urdf' in text


def test_the_viewer_layouts_plot_fields_the_controller_publishes():
    """The Foxglove and PlotJuggler layouts and the RViz config name fields and frames that
    exist: ControllerState's fields, the URDF's links (a renamed field would leave an empty
    plot without a word)."""
    import json
    import xml.etree.ElementTree as ET

    from fmtej_controller.rig import urdf_path
    from fmtej_interfaces.msg import ControllerState
    fields = set(ControllerState.get_fields_and_field_types())
    share = INSTALL / 'fmtej_bringup' / 'share' / 'fmtej_bringup'
    layout = json.loads((share / 'foxglove' / 'fmtej_layout.json').read_text())
    paths = [p['value'] for c in layout['configById'].values() for p in c.get('paths', [])]
    assert paths and all(p.split('.', 1)[1] in fields for p in paths), paths
    root = ET.parse(share / 'plotjuggler' / 'fmtej_layout.xml').getroot()
    curves = [c.get('name') for c in root.iter('curve')]
    assert curves and all(c.rsplit('/', 1)[1] in fields for c in curves), curves
    links = {k.get('name') for k in ET.parse(urdf_path()).getroot().findall('link')}
    rviz = (share / 'rviz' / 'fmtej.rviz').read_text()
    assert 'Fixed Frame: base_link' in rviz and 'base_link' in links
