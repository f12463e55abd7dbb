"""
The transforms robot_state_publisher makes from a URDF and joint positions (pure, no ROS).

On a ROS install, ``robot_state_publisher`` publishes the arm's TF (the rig launch starts it).
The wheel environment has no robot_state_publisher, so the simulated graph's
``fmtej_sim.state_publisher_node`` publishes the same transforms from these functions: for each
joint of the URDF, parent -> child = origin (xyz, rpy) then, for a revolute or continuous joint,
the rotation by its position about its axis (a prismatic joint: the translation along it). Fixed
joints give the static transforms (``/tf_static``), the others ``/tf``, as
robot_state_publisher does.
"""

from dataclasses import dataclass
import math
from typing import Mapping, Sequence
import xml.etree.ElementTree as ET

Quaternion = tuple[float, float, float, float]        # x, y, z, w
Vector3 = tuple[float, float, float]


class UrdfError(ValueError):
    """A URDF this module cannot read; the message names the joint."""


@dataclass(frozen=True)
class UrdfJoint:
    """One joint: its kind, the links it joins, its origin and axis."""

    name: str
    kind: str              # revolute, continuous, prismatic or fixed
    parent: str
    child: str
    xyz: Vector3
    rpy: Vector3
    axis: Vector3


@dataclass(frozen=True)
class Transform:
    """parent -> child: a translation (m) and a rotation (unit quaternion x, y, z, w)."""

    parent: str
    child: str
    translation: Vector3
    rotation: Quaternion


MOVING = ('revolute', 'continuous', 'prismatic')


def _vector(element: ET.Element | None, attribute: str, default: Vector3, where: str) -> Vector3:
    if element is None or element.get(attribute) is None:
        return default
    try:
        values = tuple(float(v) for v in element.get(attribute, '').split())
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UrdfError(f'{where}: {attribute}="{element.get(attribute)}" is not three numbers')
    return values  # type: ignore[return-value]


def urdf_joints(text: str) -> list[UrdfJoint]:
    """Return the joints of the URDF ``text``, in file order."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f'not a readable URDF: {exc}') from None
    joints = []
    for element in root.findall('joint'):
        name = element.get('name', '?')
        kind = element.get('type', '')
        where = f'joint {name!r}'
        if kind not in MOVING + ('fixed',):
            raise UrdfError(f'{where}: type {kind!r} is not one of {MOVING + ("fixed",)}')
        parent, child = element.find('parent'), element.find('child')
        if parent is None or child is None or not parent.get('link') or not child.get('link'):
            raise UrdfError(f'{where}: needs <parent link=...> and <child link=...>')
        origin = element.find('origin')
        axis = _vector(element.find('axis'), 'xyz', (1.0, 0.0, 0.0), where)
        norm = math.sqrt(sum(a * a for a in axis))
        if kind in MOVING and norm == 0.0:
            raise UrdfError(f'{where}: its axis is zero')
        joints.append(UrdfJoint(
            name, kind, parent.get('link', ''), child.get('link', ''),
            _vector(origin, 'xyz', (0.0, 0.0, 0.0), where),
            _vector(origin, 'rpy', (0.0, 0.0, 0.0), where),
            tuple(a / norm for a in axis) if norm else axis))   # type: ignore[arg-type]
    return joints


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> Quaternion:
    """Return the rotation of URDF's rpy (fixed axes x, then y, then z) as a quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Return the rotation ``a`` then ``b`` in ``a``'s frame (the Hamilton product a b)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def rotate(q: Quaternion, v: Vector3) -> Vector3:
    """Return the vector ``v`` rotated by the unit quaternion ``q``."""
    x, y, z, w = quaternion_multiply(quaternion_multiply(q, (v[0], v[1], v[2], 0.0)),
                                     (-q[0], -q[1], -q[2], q[3]))
    del w
    return (x, y, z)


def joint_transform(joint: UrdfJoint, position: float = 0.0) -> Transform:
    """Return parent -> child of ``joint`` at ``position`` (rad, or m for a prismatic joint)."""
    origin = quaternion_from_rpy(*joint.rpy)
    if joint.kind in ('revolute', 'continuous'):
        s, c = math.sin(position / 2), math.cos(position / 2)
        rotation = quaternion_multiply(origin, (joint.axis[0] * s, joint.axis[1] * s,
                                                joint.axis[2] * s, c))
        return Transform(joint.parent, joint.child, joint.xyz, rotation)
    if joint.kind == 'prismatic':
        shift = rotate(origin, tuple(a * position for a in joint.axis))  # type: ignore[arg-type]
        return Transform(joint.parent, joint.child,
                         tuple(o + d for o, d in zip(joint.xyz, shift)),  # type: ignore[arg-type]
                         origin)
    return Transform(joint.parent, joint.child, joint.xyz, origin)


def static_transforms(joints: Sequence[UrdfJoint]) -> list[Transform]:
    """Return the fixed joints' transforms (robot_state_publisher's ``/tf_static``)."""
    return [joint_transform(j) for j in joints if j.kind == 'fixed']


def moving_transforms(joints: Sequence[UrdfJoint],
                      positions: Mapping[str, float]) -> list[Transform]:
    """
    Return the moving joints' transforms at ``positions`` (joint name -> position).

    Joints without a position are left out, as robot_state_publisher leaves them.
    """
    return [joint_transform(j, positions[j.name]) for j in joints
            if j.kind in MOVING and j.name in positions and math.isfinite(positions[j.name])]


def chain_position(joints: Sequence[UrdfJoint], positions: Mapping[str, float],
                   root: str, link: str) -> Vector3:
    """
    Return the origin of ``link`` in the frame of ``root`` (what a TF lookup gives).

    It composes the transforms from ``link`` up to ``root``.
    """
    by_child = {j.child: j for j in joints}
    point: Vector3 = (0.0, 0.0, 0.0)
    frame = link
    while frame != root:
        joint = by_child.get(frame)
        if joint is None:
            raise UrdfError(f'link {link!r} is not below {root!r}')
        t = joint_transform(joint, positions.get(joint.name, 0.0))
        r = rotate(t.rotation, point)
        point = (r[0] + t.translation[0], r[1] + t.translation[1], r[2] + t.translation[2])
        frame = joint.parent
    return point
