"""
The rig's arm, read from its URDF: the one file that holds its mechanical numbers (pure).

``urdf/fmtej_arm.urdf`` is what robot_state_publisher and RViz draw; the controller node's
default arm model (its ``link_*`` parameters) and the simulator's ``rig`` preset
(:mod:`fmtej_sim.presets`: links, joint damping and friction, torque limit) are read from it
here, so a changed link is changed once. The
motor and gearhead figures live in :class:`fmtej_controller.faulhaber.MotorModel`.

The URDF's conventions (checked when it is read): a chain ``base_link`` - ``shoulder`` -
``link1`` - ``elbow`` - ``link2`` - ``tip`` - ``tip_link``, every joint turning about z, a
link's x axis along it; a link's length is the x offset of the next joint's origin, its
centre of mass the x of its inertial origin, its inertia the ``izz`` about that centre (the
reflected rotor is in link 1's).
"""

import functools
from pathlib import Path
import xml.etree.ElementTree as ET

from fmtej_controller.arm import dynamics_lists, PlanarArm
from fmtej_controller.safety import JointLimits, LimitsError

URDF_NAME = 'fmtej_arm.urdf'

CHAIN = (('shoulder', 'link1', 'elbow'), ('elbow', 'link2', 'tip'))
"""(joint, link, the next joint) along the arm."""


class UrdfError(ValueError):
    """A URDF that does not describe the planar 2-link arm this project models."""


def urdf_path() -> Path:
    """
    Return the arm's URDF path.

    It lies beside the sources (``<package>/urdf``), or in the install's share folder
    (``<prefix>/lib/pythonX.Y/site-packages/fmtej_controller`` ->
    ``<prefix>/share/fmtej_controller/urdf``, colcon's and apt's layout).
    """
    here = Path(__file__).parent
    candidates = (here.parent / 'urdf' / URDF_NAME,
                  here.parents[3] / 'share' / 'fmtej_controller' / 'urdf' / URDF_NAME
                  if len(here.parents) > 3 else None)
    for path in candidates:
        if path is not None and path.is_file():
            return path
    raise UrdfError(f'{URDF_NAME} not found beside {here} (looked in '
                    f'{", ".join(str(p) for p in candidates if p is not None)})')


def _floats(element, attribute, where, count=None):
    text = element.get(attribute) if element is not None else None
    if text is None:
        raise UrdfError(f'{where}: no {attribute}')
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise UrdfError(f'{where}: {attribute}={text!r} is not numbers') from None
    if count is not None and len(values) != count:
        raise UrdfError(f'{where}: {attribute} needs {count} numbers, got {text!r}')
    return values


def _chain_elements(text):
    """
    Return ({name: joint element}, {name: link element}) of a URDF's text.

    Every joint and link of :data:`CHAIN` present; a :class:`UrdfError` for bad XML or a missing
    one.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(f'not valid XML: {exc}') from None
    joints = {j.get('name'): j for j in root.findall('joint')}
    links = {k.get('name'): k for k in root.findall('link')}
    for joint, link, nxt in CHAIN:
        for name, table in ((joint, joints), (nxt, joints), (link, links)):
            if name not in table:
                raise UrdfError(f'no {name!r} in the URDF')
    return joints, links


def arm_fields_from_urdf(text: str) -> dict[str, tuple[float, ...]]:
    """
    Return {lengths, com, masses, inertias} of :class:`fmtej_controller.arm.PlanarArm`.

    They come from the text of the arm's URDF; a :class:`UrdfError` naming what is missing or not
    planar.
    """
    joints, links = _chain_elements(text)
    out: dict[str, list[float]] = {'lengths': [], 'com': [], 'masses': [], 'inertias': []}
    for joint, link, nxt in CHAIN:
        parent = joints[nxt].find('parent')
        if parent is None or parent.get('link') != link:
            raise UrdfError(f'joint {nxt!r} must hang from {link!r}')
        axis = joints[joint].find('axis')
        if axis is not None and _floats(axis, 'xyz', f'joint {joint}', 3) != [0.0, 0.0, 1.0]:
            raise UrdfError(f'joint {joint!r} must turn about z (the arm is planar)')
        x, y, _ = _floats(joints[nxt].find('origin'), 'xyz', f'joint {nxt} origin', 3)
        inertial = links[link].find('inertial')
        if inertial is None:
            raise UrdfError(f'link {link!r} has no inertial')
        cx, cy, _ = _floats(inertial.find('origin'), 'xyz', f'link {link} inertial origin', 3)
        if y != 0.0 or cy != 0.0:
            raise UrdfError(f'link {link!r}: the next joint and the centre of mass must lie on '
                            'its x axis')
        out['lengths'].append(x)
        out['com'].append(cx)
        out['masses'].append(_floats(inertial.find('mass'), 'value', f'link {link} mass', 1)[0])
        out['inertias'].append(_floats(inertial.find('inertia'), 'izz',
                                       f'link {link} inertia', 1)[0])
    return {k: tuple(v) for k, v in out.items()}


def joint_fields_from_urdf(text: str) -> dict[str, tuple[float, ...]]:
    """
    Return the rig's friction and saturation from the URDF's joints.

    {viscous, coulomb} per joint (N m s/rad, N m) from the joints' ``<dynamics damping friction>``
    and {torque_limit} of the driven joint (N m) from its ``<limit effort>``: the simulator's
    friction and saturation of the rig (its ``rig`` preset).
    """
    joints, _ = _chain_elements(text)
    viscous, coulomb = [], []
    for joint, _, _ in CHAIN:
        dynamics = joints[joint].find('dynamics')
        viscous.append(_floats(dynamics, 'damping', f'joint {joint} dynamics', 1)[0])
        coulomb.append(_floats(dynamics, 'friction', f'joint {joint} dynamics', 1)[0])
    limit = joints[CHAIN[0][0]].find('limit')
    effort = _floats(limit, 'effort', f'joint {CHAIN[0][0]} limit', 1)[0]
    return {'viscous': tuple(viscous), 'coulomb': tuple(coulomb), 'torque_limit': (effort,)}


@functools.lru_cache(maxsize=1)
def _rig_urdf() -> str:
    """Return the text of :func:`urdf_path`'s URDF, read once."""
    return urdf_path().read_text(encoding='utf-8')


@functools.lru_cache(maxsize=1)
def rig_joint_fields() -> dict[str, tuple[float, ...]]:
    """
    Return the rig's joint friction and torque limit of :func:`urdf_path`'s URDF.

    It uses :func:`joint_fields_from_urdf`.
    """
    return joint_fields_from_urdf(_rig_urdf())


@functools.lru_cache(maxsize=1)
def rig_arm_fields() -> dict[str, tuple[float, ...]]:
    """Return the rig's arm of :func:`urdf_path`'s URDF (:func:`arm_fields_from_urdf`)."""
    return arm_fields_from_urdf(_rig_urdf())


BRAKING_SHARE = 0.5
"""The share of the shoulder's effort limit the braking zone plans with
(:attr:`fmtej_controller.safety.JointLimits.braking_decel`): half the deceleration that torque
gives the straight arm, its largest inertia about the shoulder; the other half is the margin for
a drive cycle of coasting, the passive elbow's reaction and the model's error (docs/rig.md)."""


def braking_decel(effort: float, fields: dict[str, tuple[float, ...]]) -> float:
    """
    Return the deceleration (rad/s^2) the braking zone plans with.

    :data:`BRAKING_SHARE` of ``effort`` (N m) over the arm's largest inertia about the shoulder
    (elbow straight: H11 of eq. (1) at q2 = 0); ``fields`` as :func:`arm_fields_from_urdf`.
    """
    arm = PlanarArm(lengths=fields['lengths'], com=fields['com'], masses=fields['masses'],
                    inertias=fields['inertias'])
    h11 = dynamics_lists(arm, [0.0] * arm.n, [0.0] * arm.n)[0][0]
    return BRAKING_SHARE * effort / h11


def shoulder_limits_from_urdf(text: str) -> JointLimits:
    """
    Return the driven joint's soft limits from the URDF.

    Its ``<limit lower upper velocity>`` (rad, rad/s) and the braking zone's deceleration from
    its ``effort`` and the arm (:func:`braking_decel`): what the drive node enforces and the
    controller mirrors (:func:`fmtej_controller.safety.limited_torque`).
    """
    joints, _ = _chain_elements(text)
    joint = CHAIN[0][0]
    limit = joints[joint].find('limit')
    lower, upper, velocity, effort = (_floats(limit, a, f'joint {joint} limit', 1)[0]
                                      for a in ('lower', 'upper', 'velocity', 'effort'))
    try:
        return JointLimits(lower, upper, velocity,
                           braking_decel(effort, arm_fields_from_urdf(text)))
    except LimitsError as exc:
        raise UrdfError(f'joint {joint} limit: {exc}') from None


@functools.lru_cache(maxsize=1)
def rig_shoulder_limits() -> JointLimits:
    """
    Return the rig's shoulder limits of :func:`urdf_path`'s URDF.

    It uses :func:`shoulder_limits_from_urdf`.
    """
    return shoulder_limits_from_urdf(_rig_urdf())
