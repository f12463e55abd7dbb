"""The arm's URDF (fmtej_controller/urdf/fmtej_arm.urdf) against the core.

robot_state_publisher and RViz draw the arm from this file, and fmtej_controller.rig reads the
rig's links from it for the controller node and the simulator's preset. The forward
kinematics of its joint chain must be the core's.
"""

import math
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fmtej_controller.arm import forward_kinematics
from fmtej_controller.rig import (arm_fields_from_urdf, joint_fields_from_urdf, rig_arm_fields,
                                  rig_joint_fields, UrdfError)
from fmtej_sim.presets import build_plant, preset_dict

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / 'ros2_ws' / 'src' / 'fmtej_controller' / 'urdf' / 'fmtej_arm.urdf'
INSTALLED = (REPO / 'ros2_ws' / 'install' / 'fmtej_controller' / 'share' / 'fmtej_controller'
             / 'urdf' / 'fmtej_arm.urdf')
RIG = build_plant(preset_dict('rig'))


def floats(text):
    return [float(v) for v in text.split()]


def transform(xyz, rpy, angle=0.0, axis=(0.0, 0.0, 1.0)):
    """4x4 homogeneous transform of a URDF joint: origin (xyz, rpy) then rotation about axis."""
    def rot(a, k):
        c, s = math.cos(a), math.sin(a)
        i, j = [(1, 2), (2, 0), (0, 1)][k]
        r = np.eye(3)
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        return r
    r = rot(rpy[2], 2) @ rot(rpy[1], 1) @ rot(rpy[0], 0)
    assert axis == (0.0, 0.0, 1.0), 'the planar arm turns about z'
    t = np.eye(4)
    t[:3, :3] = r @ rot(angle, 2)
    t[:3, 3] = xyz
    return t


class Urdf:
    def __init__(self, path):
        self.root = ET.parse(path).getroot()
        self.joints = {j.get('name'): j for j in self.root.findall('joint')}
        self.links = {k.get('name'): k for k in self.root.findall('link')}

    def chain(self, link):
        """Joints from base_link to ``link``."""
        by_child = {j.find('child').get('link'): j for j in self.joints.values()}
        out = []
        while link in by_child:
            joint = by_child[link]
            out.append(joint)
            link = joint.find('parent').get('link')
        assert link == 'base_link'
        return out[::-1]

    def position(self, link, q):
        t = np.eye(4)
        for joint in self.chain(link):
            origin = joint.find('origin')
            xyz = floats(origin.get('xyz', '0 0 0'))
            rpy = floats(origin.get('rpy', '0 0 0'))
            angle = q.get(joint.get('name'), 0.0) if joint.get('type') != 'fixed' else 0.0
            axis = joint.find('axis')
            axis = tuple(floats(axis.get('xyz'))) if axis is not None else (0.0, 0.0, 1.0)
            t = t @ transform(xyz, rpy, angle, axis)
        return t[:3, 3]


def test_urdf_is_installed_as_written():
    assert INSTALLED.read_bytes() == URDF.read_bytes()


def test_urdf_forward_kinematics_is_the_cores():
    urdf = Urdf(URDF)
    rng = np.random.default_rng(3)
    for q in rng.uniform(-math.pi, math.pi, size=(50, 2)):
        angles = {'shoulder': q[0], 'elbow': q[1]}
        tip = forward_kinematics(RIG.arm, q)
        elbow = RIG.arm.lengths[0] * np.array([math.cos(q[0]), math.sin(q[0])])
        for link, point in (('link2', elbow), ('tip_link', tip), ('elbow_marker', elbow),
                            ('tip_marker', tip)):
            np.testing.assert_allclose(urdf.position(link, angles)[:2], point, atol=1e-12)


def test_urdf_joints_are_one_driven_and_one_passive():
    urdf = Urdf(URDF)
    assert urdf.joints['shoulder'].get('type') == 'revolute'
    assert urdf.joints['elbow'].get('type') == 'continuous'      # passive, no stop


def test_the_rig_presets_friction_and_limit_are_the_urdfs_joints():
    fields = joint_fields_from_urdf(URDF.read_text())
    assert RIG.viscous == fields['viscous'] and RIG.coulomb == fields['coulomb']
    assert RIG.torque_limit == fields['torque_limit']
    assert rig_joint_fields() == fields
    # The breakaway level the URDF has no field for stays above the Coulomb level it reads.
    assert RIG.static[0] >= RIG.coulomb[0]


def test_the_rig_arm_is_the_urdfs_links_read_once():
    text = URDF.read_text()
    fields = arm_fields_from_urdf(text)
    assert fields['lengths'] == (0.4, 0.4)            # the joint origins along each link
    # The node's default model and the simulator's preset are what the file says, and a
    # changed file changes them: nothing else holds the numbers.
    assert rig_arm_fields() == fields
    assert RIG.arm.inertias == fields['inertias'] and RIG.arm.masses == fields['masses']
    heavier = text.replace('<mass value="0.25"/>', '<mass value="0.3"/>')
    assert arm_fields_from_urdf(heavier)['masses'] == (0.3, fields['masses'][1])


@pytest.mark.parametrize('change, word', [
    (('<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>'), 'about z'),
    (('<joint name="tip" type="fixed">', '<joint name="tap" type="fixed">'), "'tip'"),
    (('<mass value="0.15"/>', '<mass value="heavy"/>'), 'link2 mass'),
    (('<origin xyz="0.4 0 0.01" rpy="0 0 0"/>', '<origin xyz="0.4 0.1 0.01" rpy="0 0 0"/>'),
     'x axis'),
    (('</robot>', ''), 'not valid XML'),
])
def test_a_urdf_that_is_not_the_planar_arm_is_refused_naming_what(change, word):
    text = URDF.read_text()
    assert change[0] in text
    with pytest.raises(UrdfError, match=word):
        arm_fields_from_urdf(text.replace(change[0], change[1], 1))


def test_the_tf_of_urdf_tf_is_the_urdfs_chain_for_every_link():
    """fmtej_controller.urdf_tf (the wheel environment's robot_state_publisher) composes the
    same transforms as the URDF's chain, read independently here with matrices."""
    from fmtej_controller import urdf_tf
    urdf, joints = Urdf(URDF), urdf_tf.urdf_joints(URDF.read_text())
    rng = np.random.default_rng(5)
    links = [k for k in urdf.links if k != 'base_link']
    for q in rng.uniform(-math.pi, math.pi, size=(20, 2)):
        angles = {'shoulder': q[0], 'elbow': q[1]}
        for link in links:
            np.testing.assert_allclose(urdf_tf.chain_position(joints, angles, 'base_link', link),
                                       urdf.position(link, angles), atol=1e-12)
    # rpy about fixed axes x, y, z, as URDF's (the arm's own origins are all rpy 0).
    for rpy in rng.uniform(-math.pi, math.pi, size=(20, 3)):
        v = rng.normal(size=3)
        np.testing.assert_allclose(urdf_tf.rotate(urdf_tf.quaternion_from_rpy(*rpy), v),
                                   transform((0, 0, 0), rpy)[:3, :3] @ v, atol=1e-12)
    # Fixed joints are static, moving ones need a position.
    assert {t.child for t in urdf_tf.static_transforms(joints)} >= {'tip_link', 'base_marker'}
    moving = urdf_tf.moving_transforms(joints, {'shoulder': 0.3})
    assert [t.child for t in moving] == ['link1']
