"""
Camera-info YAML, the format ROS camera drivers and camera_calibration write (pure).

The file (``camera_calibration_parsers``' YAML)::

    image_width: 640
    image_height: 480
    camera_name: fmtej_camera
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}

:func:`load_camera_info` returns the fields of a sensor_msgs/CameraInfo (``width``,
``height``, ``distortion_model``, ``d``, ``k``, ``r``, ``p``) as plain lists, and
:func:`dump_camera_info` writes them back (atomically); :func:`check_camera_info` checks
fields that came from elsewhere (the camera node's ``set_camera_info`` service, which
camera_calibration calls to commit a calibration); no rclpy.
"""

from collections.abc import Mapping
import math
import os
from pathlib import Path
from typing import Any

from fmtej_vision.errors import CalibrationError
import yaml

_MATRICES = (('camera_matrix', 'k', 3, 3), ('rectification_matrix', 'r', 3, 3),
             ('projection_matrix', 'p', 3, 4))


def _matrix(doc, key, rows, cols, where):
    block = doc.get(key)
    if not isinstance(block, dict) or 'data' not in block:
        raise CalibrationError(f'{where}: {key} needs rows, cols and data')
    data = [float(v) for v in block['data']]
    if (block.get('rows'), block.get('cols')) != (rows, cols) or len(data) != rows * cols:
        raise CalibrationError(f'{where}: {key} must be {rows}x{cols} with {rows * cols} '
                               f'values, got {block.get("rows")}x{block.get("cols")} and '
                               f'{len(data)}')
    if not all(math.isfinite(v) for v in data):
        raise CalibrationError(f'{where}: {key} has a value that is not finite')
    return data


def load_camera_info(path: str | Path) -> dict[str, Any]:
    """
    Read the CameraInfo fields from a camera-info YAML file.

    :raises CalibrationError: saying what is wrong.
    """
    try:
        doc = yaml.safe_load(open(path).read())
    except (OSError, yaml.YAMLError) as exc:
        raise CalibrationError(f'cannot read camera info {path}: {exc}') from None
    if not isinstance(doc, dict):
        raise CalibrationError(f'{path}: not a camera-info mapping')
    try:
        width, height = int(doc['image_width']), int(doc['image_height'])
    except (KeyError, TypeError, ValueError):
        raise CalibrationError(f'{path}: image_width and image_height are required') from None
    fields = {'width': width, 'height': height,
              'distortion_model': str(doc.get('distortion_model', 'plumb_bob'))}
    for key, name, rows, cols in _MATRICES:
        fields[name] = _matrix(doc, key, rows, cols, path)
    d = doc.get('distortion_coefficients', {'rows': 1, 'cols': 5, 'data': [0.0] * 5})
    fields['d'] = _matrix(doc | {'distortion_coefficients': d}, 'distortion_coefficients', 1,
                          len(d.get('data', [])), path)
    return fields


def check_camera_info(fields: Mapping[str, Any], width: int | None = None,
                      height: int | None = None) -> dict[str, Any]:
    """
    Check CameraInfo ``fields`` and return them as plain lists.

    ``width`` and ``height``, when given, are the frames' own: a calibration of another image
    size is refused.

    :raises CalibrationError: saying what is wrong.
    """
    out: dict[str, Any] = {'width': int(fields['width']), 'height': int(fields['height']),
                           'distortion_model': str(fields['distortion_model'])}
    if out['width'] <= 0 or out['height'] <= 0:
        raise CalibrationError(f'image size {out["width"]}x{out["height"]} is not positive')
    if width is not None and (out['width'], out['height']) != (width, height):
        raise CalibrationError(f'the calibration is for {out["width"]}x{out["height"]} '
                               f'images, the camera gives {width}x{height}')
    for name, count in (('k', 9), ('r', 9), ('p', 12), ('d', None)):
        values = [float(v) for v in fields[name]]
        if count is not None and len(values) != count:
            raise CalibrationError(f'{name} needs {count} values, got {len(values)}')
        if not all(math.isfinite(v) for v in values):
            raise CalibrationError(f'{name} has a value that is not finite')
        out[name] = values
    if not (out['k'][0] > 0.0 and out['k'][4] > 0.0):
        raise CalibrationError(f'the focal lengths fx, fy must be > 0, got {out["k"][0]}, '
                               f'{out["k"][4]}')
    return out


def dump_camera_info(fields: Mapping[str, Any], path: str | Path,
                     camera_name: str = 'fmtej_camera') -> str | Path:
    """Write CameraInfo ``fields`` (as :func:`load_camera_info` returns) to ``path``."""
    doc = {'image_width': int(fields['width']), 'image_height': int(fields['height']),
           'camera_name': camera_name}
    for key, name, rows, cols in _MATRICES:
        if key == 'rectification_matrix':
            doc['distortion_model'] = fields['distortion_model']
            doc['distortion_coefficients'] = {'rows': 1, 'cols': len(fields['d']),
                                              'data': [float(v) for v in fields['d']]}
        doc[key] = {'rows': rows, 'cols': cols, 'data': [float(v) for v in fields[name]]}
    # Atomically: a crash while writing leaves the old calibration, not half of a new one.
    tmp = Path(str(path) + '.tmp')
    with open(tmp, 'w') as handle:
        yaml.safe_dump(doc, handle, sort_keys=False)
    os.replace(tmp, path)
    return path
