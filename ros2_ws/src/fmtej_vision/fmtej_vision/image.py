"""
sensor_msgs/Image fields <-> numpy arrays, without cv_bridge and without rclpy.

The functions take the message's plain fields (encoding, height, width, step, data), so the
node passes ``msg.encoding, msg.height, ...`` and the tests pass bytes.
"""

import array
from typing import Any

from fmtej_vision.errors import ImageFormatError
import numpy as np

# encoding -> channels; rgb8 / rgba8 / bgra8 are converted to BGR.
ENCODINGS = {'bgr8': 3, 'rgb8': 3, 'bgra8': 4, 'rgba8': 4, 'mono8': 1}


def image_to_array(encoding: str, height: int, width: int, step: int,
                   data: bytes | bytearray | memoryview | array.array | np.ndarray) -> np.ndarray:
    """
    Return the frame of an Image message as (H, W, 3) BGR uint8, or (H, W) uint8 for mono8.

    :param data: the message's ``data`` (bytes, bytearray, array.array('B') or a buffer).
    :raises ImageFormatError: unsupported encoding, zero size, a step shorter than a row, or
        data whose length is not ``step * height`` (empty or truncated frames).
    """
    if encoding not in ENCODINGS:
        raise ImageFormatError(f'image encoding {encoding!r} is not supported: publish one of '
                               f'{", ".join(ENCODINGS)} (8 bits per channel)')
    if height <= 0 or width <= 0:
        raise ImageFormatError(f'image of {width}x{height} pixels is empty: the camera sent no '
                               'frame')
    channels = ENCODINGS[encoding]
    row = width * channels
    if step < row:
        raise ImageFormatError(f'image step {step} bytes is shorter than a {encoding} row of '
                               f'{width} pixels ({row} bytes): fix the step field')
    try:
        buf = np.frombuffer(memoryview(data).cast('B'), dtype=np.uint8)
    except TypeError:                     # a plain sequence of ints
        buf = np.asarray(data, dtype=np.uint8).ravel()
    if buf.size != step * height:
        what = 'empty' if buf.size == 0 else ('truncated' if buf.size < step * height
                                              else 'too long')
        raise ImageFormatError(f'image data is {what}: {buf.size} bytes for step {step} x '
                               f'height {height} = {step * height} bytes')
    frame = buf.reshape(height, step)[:, :row]
    if channels == 1:
        return frame.reshape(height, width)
    frame = frame.reshape(height, width, channels)
    if encoding == 'bgr8':
        return frame
    if encoding == 'bgra8':
        return np.ascontiguousarray(frame[..., :3])
    return np.ascontiguousarray(frame[..., 2::-1])     # rgb8 / rgba8 -> BGR


def array_to_fields(frame: np.ndarray) -> dict[str, Any]:
    """
    Return the Image message fields for a (H, W, 3) BGR or (H, W) uint8 array.

    The fields are a dict(height, width, encoding, is_bigendian, step, data) with data as
    bytes.
    """
    frame = np.ascontiguousarray(frame)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3) or (
            frame.ndim == 3 and frame.shape[2] != 3):
        raise ImageFormatError('array_to_fields needs a uint8 (H, W, 3) BGR or (H, W) frame, '
                               f'got {frame.dtype} {frame.shape}')
    channels = 1 if frame.ndim == 2 else 3
    return {'height': frame.shape[0], 'width': frame.shape[1],
            'encoding': 'mono8' if channels == 1 else 'bgr8', 'is_bigendian': 0,
            'step': frame.shape[1] * channels, 'data': frame.tobytes()}
