"""The packages a package's launch files start nodes of or read files from (for the packaging
tests: such a use is a dependency as much as an import is)."""

import ast


def launched_packages(package_dir):
    """{package name: 'file starts or reads it'} from every ``Node``, ``LifecycleNode`` and
    ``FindPackageShare`` call with a literal package in the .py files under ``package_dir``."""
    found = {}
    for path in sorted(package_dir.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if not (isinstance(node, ast.Call) and getattr(node.func, 'id', None) in (
                    'Node', 'LifecycleNode', 'FindPackageShare')):
                continue
            for value in [k.value for k in node.keywords if k.arg == 'package'] + node.args[:1]:
                if isinstance(value, ast.Constant) and isinstance(value.value, str):
                    found.setdefault(value.value, f'{path.name} starts or reads {value.value}')
    return found
