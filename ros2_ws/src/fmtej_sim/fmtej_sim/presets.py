"""
Plant presets: the paper's section-5 arm (Table 5) and a rig-like arm.

Numbers the paper gives are marked (paper); the others are this project's choices, argued in
docs/plant.md. A preset is a dict of PlantParams fields (with the arm as a dict of PlanarArm
fields) so that a scenario file can override any single value.
"""

import copy
import math
from typing import Any

from fmtej_controller.arm import PlanarArm
from fmtej_controller.faulhaber import MotorModel
from fmtej_controller.rig import rig_arm_fields, rig_joint_fields
from fmtej_sim.plant import LOOP_FIELDS, PlantConfigError, PlantParams

# Viscous damping of the passive elbow (N m s/rad). The paper gives none. An elbow on a pair of
# small ball bearings with a cable to the camera marker has damping of this order; without any
# damping the uncontrolled null motion drifts the elbow until Ja~ = 0 (docs/plant.md shows the
# effect with numbers), so the value is a preset field that every scenario can change.
ELBOW_DAMPING = 0.005

# Faulhaber 2342L012 with a 14:1 planetary gearhead (docs/plant.md), as the drive node models
# it (fmtej_controller.faulhaber.MotorModel): the IE2-512 encoder's counts per motor turn times
# the gear ratio at the joint. The rotor's reflected inertia is in the URDF's link 1.
_MOTOR = MotorModel()
RIG_ENCODER_COUNTS = _MOTOR.encoder_counts * abs(_MOTOR.gear_ratio)

LOOP_PRESETS = {
    # Every sensor read and every command applied at each control tick: the offline ideal.
    'ideal': dict.fromkeys(LOOP_FIELDS, 0.0),
    # The lab rig as this project measures and estimates it (docs/plant.md, 'The loop'): the
    # drive's 100 Hz cycle, 2 ms from the POS reading to the controller and 1.5 ms from the
    # command to the motor (3.4 ms measured end to end through the emulated drive), a 60 fps
    # USB camera whose angle arrives 35 ms after mid-exposure.
    'rig': {'shoulder_rate_hz': 100.0, 'shoulder_latency_s': 0.002, 'shoulder_jitter_s': 0.001,
            'elbow_rate_hz': 60.0, 'elbow_latency_s': 0.035, 'elbow_jitter_s': 0.004,
            'actuation_delay_s': 0.0015, 'actuation_jitter_s': 0.0005},
    # A slower camera and a slower serial path (issue #12's second bound): 30 fps, 50 ms;
    # 5 ms from the encoder to the controller.
    'rig_slow': {'shoulder_rate_hz': 100.0, 'shoulder_latency_s': 0.005,
                 'shoulder_jitter_s': 0.001, 'elbow_rate_hz': 30.0, 'elbow_latency_s': 0.05,
                 'elbow_jitter_s': 0.004, 'actuation_delay_s': 0.0015,
                 'actuation_jitter_s': 0.0005},
}
"""Loop timings (:data:`fmtej_sim.plant.LOOP_FIELDS`) by name, for ``plant.loop`` in a
scenario: the named timing replaces the preset's, and single fields can still override it."""

PRESETS = {
    'table5': {
        'arm': {'lengths': [0.5, 0.5], 'com': [0.25, 0.25], 'masses': [0.5, 0.5],   # paper
                'inertias': [0.01, 0.01], 'active': [0], 'task': ['y'], 'gravity': 0.0},
        'viscous': [0.0, ELBOW_DAMPING],
        'coulomb': [0.1, 0.0],              # paper: Fc = -0.1 sign(q1') N m
        'static': [0.1, 0.0],
        'deadband': [0.0],
        'torque_limit': [0.5],              # paper: +-0.5 N m
        'backlash': [0.0],
        'encoder_counts': [0.0, 0.0],
        'position_noise': [0.0, 0.0],
        'velocity_noise': [0.0, 0.0],
        'substeps': 1,
        'event_splits': 4,
        **LOOP_PRESETS['ideal'],            # the paper's simulation: measure, compute, act
    },
    'rig': {
        # The rig's links from its URDF (fmtej_controller.rig): 0.4 m links (paper), aluminium
        # bars of 0.25 and 0.15 kg treated as uniform rods, the rotor reflected on link 1.
        'arm': {**{k: list(v) for k, v in rig_arm_fields().items()},
                'active': [0], 'task': ['y'], 'gravity': 0.0},
        # From the URDF's joints too: viscous (gearhead and bearing losses at the shoulder, the
        # elbow's bearings) and kinetic Coulomb friction (gearhead and brushes), and the
        # shoulder's torque limit.
        **{k: list(v) for k, v in rig_joint_fields().items()},
        'static': [0.06, 0.0],              # breakaway at the shoulder, above its Coulomb level
        'deadband': [0.01],                 # amplifier deadband at the joint
        'backlash': [0.0],
        'encoder_counts': [RIG_ENCODER_COUNTS, 0.0],
        'position_noise': [0.0, math.radians(0.05)],   # elbow from the camera
        'velocity_noise': [0.0005, 0.005],
        'substeps': 1,
        'event_splits': 4,
        **LOOP_PRESETS['rig'],              # the rig's loop (docs/plant.md)
    },
}


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def loop_names() -> tuple[str, ...]:
    return tuple(LOOP_PRESETS)


def loop_preset(name: str) -> dict[str, float]:
    """Return the timing fields of a loop of :data:`LOOP_PRESETS` (a copy)."""
    if name not in LOOP_PRESETS:
        raise PlantConfigError(f'unknown loop {name!r}; choose one of {loop_names()}')
    return dict(LOOP_PRESETS[name])


def preset_dict(name: str) -> dict[str, Any]:
    """
    Return a deep copy of a preset's fields.

    It is to be overridden and passed to :func:`build_plant`.
    """
    if name not in PRESETS:
        raise PlantConfigError(f'unknown plant preset {name!r}; choose one of {preset_names()}')
    return copy.deepcopy(PRESETS[name])


def build_plant(fields: dict[str, Any]) -> PlantParams:
    """Build PlantParams from a dict of fields (as in :data:`PRESETS`); unknown keys are errors."""
    fields = dict(fields)
    arm_fields = dict(fields.pop('arm'))
    known_arm = {'lengths', 'com', 'masses', 'inertias', 'active', 'task', 'gravity'}
    unknown = set(arm_fields) - known_arm
    if unknown:
        raise PlantConfigError(f'unknown arm field(s) {sorted(unknown)}; '
                               f'known: {sorted(known_arm)}')
    known = {'viscous', 'coulomb', 'static', 'deadband', 'torque_limit', 'backlash',
             'encoder_counts', 'position_noise', 'velocity_noise', 'substeps',
             'event_splits', *LOOP_FIELDS}
    unknown = set(fields) - known
    if unknown:
        raise PlantConfigError(f'unknown plant field(s) {sorted(unknown)}; known: {sorted(known)}')
    arm_args: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                for k, v in arm_fields.items()}
    arm = PlanarArm(**arm_args)
    return PlantParams(arm=arm, **fields)
