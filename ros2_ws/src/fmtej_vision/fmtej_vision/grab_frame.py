"""
``fmtej-grab-frame``: one frame of ``camera/image_raw`` saved as an image file.

For the plane calibration (``fmtej-calibrate --image``) while the camera node keeps running:
the node subscribes with sensor-data QoS (any camera driver matches), converts the first
frame that arrives (bgr8, rgb8 or mono8; fmtej_vision.image) and writes it with OpenCV.

Usage: ``ros2 run fmtej_vision fmtej-grab-frame target.png [--topic camera/image_raw]
[--timeout 10]``. Exit status 0 when written, 1 when no frame came in time, 2 on bad input.
"""

import argparse
import sys
import time

import cv2
from fmtej_vision.errors import VisionError
from fmtej_vision.image import image_to_array
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image


def main(argv: list[str] | None = None) -> int:
    """Save one frame; return the exit status."""
    parser = argparse.ArgumentParser(prog='fmtej-grab-frame',
                                     description=__doc__.strip().split('\n')[0])
    parser.add_argument('output', help='image file to write (.png keeps every pixel)')
    parser.add_argument('--topic', default='camera/image_raw')
    parser.add_argument('--timeout', type=float, default=10.0, help='seconds to wait')
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv if argv is not None
                                                             else sys.argv)[1:])
    rclpy.init(args=argv)
    node = rclpy.create_node('fmtej_grab_frame')
    frames = []
    node.create_subscription(Image, args.topic, frames.append, qos_profile_sensor_data)
    try:
        deadline = time.monotonic() + args.timeout
        while not frames and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not frames:
            print(f'fmtej-grab-frame: no frame on {args.topic} in {args.timeout:g} s: is the '
                  'camera running?', file=sys.stderr)
            return 1
        msg = frames[0]
        try:
            frame = image_to_array(msg.encoding, msg.height, msg.width, msg.step, msg.data)
        except VisionError as exc:
            print(f'fmtej-grab-frame: {exc}', file=sys.stderr)
            return 2
        if not cv2.imwrite(args.output, frame):
            print(f'fmtej-grab-frame: cannot write {args.output} (its folder, its suffix?)',
                  file=sys.stderr)
            return 2
        print(f'wrote {args.output}: {msg.width}x{msg.height} {msg.encoding}')
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
