"""Point the ROS 2 message wheels' exported CMake targets at this interpreter's headers.

    .venv/bin/python scripts/fix_wheel_cmake.py      (scripts/bootstrap.sh runs it)

Why: the ros-*-msgs wheels on PyPI (std_msgs, geometry_msgs, ...) were built in a manylinux
image, and each one's share/<pkg>/cmake/export_<pkg>__rosidl_generator_pyExport.cmake gives its
<pkg>__rosidl_generator_py target the include directories of that build machine:
/opt/python/cp311-cp311/include/python3.11 and .../site-packages/numpy/_core/include. Neither
exists here, so CMake refuses to generate any interface package that depends on those messages
(ros2_ws/src/fmtej_interfaces, ros2_ws/wheel_env/tf2_msgs). This rewrites those two paths to
the running interpreter's include directory (sysconfig) and numpy.get_include().

Run it with the venv's python after every install of requirements.txt (pip puts the wheels'
original files back). Idempotent: a file already rewritten has nothing left to match, and is
not touched. Exits non-zero when the headers the build needs are missing (a Python without
its development headers: on Debian/Ubuntu, apt-get install python3.11-dev) or when a path of
the build machine is left in any of the venv's CMake files.
"""

import glob
import os
import re
import sys
import sysconfig

BUILD_PYTHON_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+/include/python3\.\d+')
BUILD_NUMPY_INCLUDE = re.compile(
    r'/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include')


def main() -> int:
    import numpy

    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    if not os.path.isfile(os.path.join(python_include, 'Python.h')):
        print(f'fix_wheel_cmake: no Python.h in {python_include}: install the development '
              'headers of this Python (Debian/Ubuntu: apt-get install python3.11-dev)',
              file=sys.stderr)
        return 1
    if not os.path.isfile(os.path.join(numpy_include, 'numpy', 'arrayobject.h')):
        print(f'fix_wheel_cmake: no numpy/arrayobject.h in {numpy_include}', file=sys.stderr)
        return 1

    share = os.path.join(sys.prefix, 'share')
    pattern = os.path.join(share, '*', 'cmake', 'export_*__rosidl_generator_pyExport.cmake')
    rewritten = 0
    for path in sorted(glob.glob(pattern)):
        with open(path, encoding='utf-8') as f:
            text = f.read()
        # Numpy first: its path does not contain the Python include path, but keep it exact.
        new = BUILD_NUMPY_INCLUDE.sub(lambda _: numpy_include, text)
        new = BUILD_PYTHON_INCLUDE.sub(lambda _: python_include, new)
        if new != text:
            with open(path + '.tmp', 'w', encoding='utf-8') as f:
                f.write(new)
            os.replace(path + '.tmp', path)
            rewritten += 1

    left = [p for p in sorted(glob.glob(os.path.join(share, '*', 'cmake', '*.cmake')))
            if '/opt/python/' in open(p, encoding='utf-8', errors='replace').read()]
    if left:
        print('fix_wheel_cmake: paths of the wheels\' build machine (/opt/python/...) left in:\n  '
              + '\n  '.join(left), file=sys.stderr)
        return 1
    if rewritten:
        print(f'fix_wheel_cmake: rewrote {rewritten} file(s) under {share}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
