"""mypy over the pure modules (every module of the three packages that imports no ROS at its
top): the type hints they carry must agree with the code (issue #14)."""

import ast
from pathlib import Path
import re
import subprocess
import sys

SRC = Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src'
PACKAGES = ('fmtej_controller', 'fmtej_sim', 'fmtej_vision')
ROS_IMPORT = re.compile(r'^(from|import) (rclpy|rcl_interfaces|sensor_msgs|std_msgs|'
                        r'diagnostic_msgs|geometry_msgs|rosgraph_msgs|std_srvs|'
                        r'builtin_interfaces)\b', re.M)


def pure_modules():
    return sorted(path for package in PACKAGES for path in (SRC / package / package).glob('*.py')
                  if not ROS_IMPORT.search(path.read_text(encoding='utf-8')))


def test_the_pure_modules_are_many_and_none_imports_ros():
    modules = pure_modules()
    names = {p.stem for p in modules}
    # The cores the nodes adapt are among them (a regex gone wrong would check nothing).
    assert {'arm', 'laws', 'fuzzy', 'supervisor', 'sampling', 'scenario', 'plant', 'metrics',
            'detection', 'calibration'} <= names, names
    assert not names & {'controller_node', 'plant_node', 'vision_node', 'drive_node'}


def test_mypy_finds_no_type_error_in_the_pure_modules(tmp_path):
    paths = ':'.join(str(SRC / package) for package in PACKAGES)
    result = subprocess.run(
        [sys.executable, '-m', 'mypy', '--python-version', '3.11', '--ignore-missing-imports',
         # The packages' launch/ folders on MYPYPATH are no 'launch' package (ROS's).
         '--no-namespace-packages',
         '--follow-imports=silent', '--no-site-packages', '--cache-dir', str(tmp_path),
         *map(str, pure_modules())],
        capture_output=True, text=True, env={'MYPYPATH': paths, 'PATH': '/usr/bin:/bin'},
        timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Success: no issues found' in result.stdout


def unannotated(path):
    """'name (line)' of each public function of the module at ``path``, and each public method
    of its public classes, with a parameter (beyond self/cls) or the return left unannotated."""
    found = []

    def visit(body, owner=''):
        for node in body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith('_'):
                visit(node.body, f'{node.name}.')
            elif (isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
                  and not node.name.startswith('_')):
                a = node.args
                params = [p for p in a.posonlyargs + a.args + a.kwonlyargs
                          if p.arg not in ('self', 'cls')]
                params += [p for p in (a.vararg, a.kwarg) if p is not None]
                if node.returns is None or any(p.annotation is None for p in params):
                    found.append(f'{owner}{node.name} (line {node.lineno})')

    visit(ast.parse(path.read_text(encoding='utf-8')).body)
    return found


def test_every_public_function_of_the_pure_modules_is_annotated():
    missing = {f'{p.parent.name}/{p.name}': names for p in pure_modules()
               if (names := unannotated(p))}
    assert not missing, '\n'.join(f'{m}: {", ".join(n)}' for m, n in missing.items())


def test_the_annotation_check_sees_what_is_missing(tmp_path):
    module = tmp_path / 'm.py'
    module.write_text('def a(x: int) -> int:\n    return x\n\n'
                      'def b(x) -> int:\n    return x\n\n'
                      'class C:\n    def c(self, y: float):\n        return y\n\n'
                      '    def _private(self, z):\n        return z\n')
    assert unannotated(module) == ['b (line 4)', 'C.c (line 8)']
