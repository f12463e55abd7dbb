"""
What the controller node runs on (pure, no ROS).

Its own parameters, the check of their names, the law's configuration built from them, and the
layout of its per-step state message.

:mod:`fmtej_controller.controller_node` declares :class:`NodeSettings` as ROS parameters
(:func:`fmtej_controller.node_runner.declare_parameters`) and the law's settings from the
chosen law's own configuration (:func:`fmtej_controller.registry.controller_config`); this module
turns what was declared into the controller's configuration and the rows of ``fmtej/state``.
"""

from dataclasses import dataclass, replace
import math
from typing import Any, Mapping, Optional, Sequence

from fmtej_controller.fuzzy import FuzzyConfigError
from fmtej_controller.laws import ControlConfigError, INTERNAL_NAMES
from fmtej_controller.parameters import described, nested_fields
from fmtej_controller.registry import controller_config, CONTROLLER_NAMES
from fmtej_controller.rig import rig_shoulder_limits
from fmtej_controller.trajectories import PAPER_TRAJECTORIES

TRIGGERS = ('timer', 'sample')
"""What steps the law outside lockstep (the ``trigger`` parameter)."""

_URDF_LIMITS = rig_shoulder_limits()

JOINT_NAMES = ('shoulder', 'elbow')
"""The rig's joints, in the order of the arm model (joint 0 active, joint 1 passive): the
default of the ``joint_names`` parameter."""

STATE_NAMES = ('tau_cmd', 'y_des', 'y', 'step_time', 'commanded', 'tick') + INTERNAL_NAMES
"""The entries of fmtej/state (sensor_msgs/JointState, ``name`` and ``position``): the
command (N m), the reference and the end-effector the law used (m; NaN when the tick had no law
step), the node time of the step (s), whether this tick sent a command (1: a law step or a
hold's zero; 0: nothing was due), the lockstep tick it answers (-1 without lockstep), then the
law's internals (:data:`fmtej_controller.laws.INTERNAL_NAMES`)."""


@dataclass(frozen=True)
class NodeSettings:
    """
    The controller node's own parameters.

    The law's come from its configuration, the arm model's from the rig's URDF. They are declared
    from these fields by :func:`fmtej_controller.node_runner.declare_parameters`.
    """

    controller: str = described(
        'fmtej_rig', f'controller: one of {", ".join(CONTROLLER_NAMES)} (fmtej_rig: the fuzzy '
        "MTEJ for the rig's loop, docs/control-laws.md; ann: the section-5 neural-network "
        'baseline)', read_only=True)
    control_rate_hz: float = described(1000.0, 'timer rate of the control step', unit='Hz',
                                       low=10.0, high=5000.0, read_only=True)
    trajectory: str = described(
        'case2', f'reference: {", ".join(PAPER_TRAJECTORIES)}, or setpoint (targets y in m on '
        'fmtej/setpoint, geometry_msgs/PointStamped)', read_only=True)
    setpoint_rate: float = described(
        10.0, 'with trajectory setpoint: the reference moves to a new target as eq. (29), '
        'y0 + (y - y0)(1 - exp(-rate t)); 10 as case 2', unit='1/s', low=0.01, high=1000.0)
    stale_timeout_s: float = described(0.05, 'a measurement older than this commands zero '
                                       'torque', unit='s', low=1e-3, high=10.0)
    watchdog_timeout_s: float = described(
        0.5, 'wall-clock seconds without any measurement after which zero torque is commanded '
        'even when the node clock stands still (sim time with a dead /clock)', unit='s',
        low=0.01, high=60.0)
    fresh_samples_only: bool = described(
        True, 'compute and publish only on a new shoulder sample (a new stamp); a tick without '
        'one does nothing: a timer faster than the drive must not feed the law repeated '
        'samples, nor flood the drive with commands', read_only=True)
    trigger: str = described(
        'timer', 'what steps the law: timer (a fresh sample is taken up at the next tick of '
        "control_rate_hz) or sample (in the shoulder sample's own callback: no wait for a "
        'tick; the timer then only supervises, at control_rate_hz / 10)', read_only=True)
    max_input_rate_hz: float = described(
        2000.0, 'input flood guard: measurements beyond this sustained rate per topic (bursts '
        'of 0.05 s of it pass) are dropped on arrival and counted, and /diagnostics warns; the '
        'fastest sensor here is the 1 kHz simulated plant, so twice that. 0 = no limit; never '
        'applied in lockstep (every sample counts there)', unit='msg/s', low=0.0, high=1e6,
        read_only=True)
    lockstep: bool = described(
        False, "step on the plant's sim/lockstep ticks (a simulated plant in sim time that "
        'waits for each answer) instead of on the timer: each tick is answered once, on '
        'fmtej/state, after every sample it announces has come; the reliable sample '
        'subscriptions it needs are made too', read_only=True)
    wait_for_state_subscribers: int = described(
        0, 'in lockstep, answer no tick before fmtej/state has this many matched '
        'subscriptions (the plant and a recorder: 2), so a recording holds every step from '
        'the first', read_only=True)
    reference_at_zero: bool = described(
        False, "the reference's t = 0 is node time 0 (a simulation that starts at 0) instead "
        'of the first control step', read_only=True)
    observer_horizon_s: float = described(
        -1.0, 'for a controller with an observer (fmtej_rig): how far ahead it predicts the '
        "state, the loop's actuation delay; < 0: the controller's own (1.5 ms)", unit='s',
        low=-1.0, high=0.5, read_only=True)
    position_limits_rad: tuple = described(
        (_URDF_LIMITS.lower, _URDF_LIMITS.upper), "the shoulder's soft position limits "
        "[lower, upper], mirrored from the drive node (the same default, the URDF's): a law "
        'torque pushing the shoulder further beyond one is sent as zero, and one towards it '
        'within the braking zone is limited', unit='rad',
        read_only=True)
    velocity_limit_radps: float = described(
        _URDF_LIMITS.velocity, "the shoulder's soft speed limit, mirrored from the drive node "
        "(default the URDF's): a law torque speeding the shoulder up beyond it is sent as zero",
        unit='rad/s', low=1e-3, high=1e4, read_only=True)
    braking_decel_radps2: float = described(
        _URDF_LIMITS.braking_decel, 'the deceleration the braking zone before each position '
        "limit plans with, mirrored from the drive node (default the URDF's): a shoulder "
        'coming faster than it can stop at the limit is braked with the full torque limit',
        unit='rad/s^2', low=1e-3, high=1e6, read_only=True)
    joint_names: tuple = described(
        JOINT_NAMES, "the names of the arm model's joints in the joint messages, in model "
        'order (the active shoulder, then the passive elbow)', read_only=True)


def check_settings(controller: str, trajectory: str, trigger: str, lockstep: bool,
                   use_sim_time: bool) -> None:
    """
    Check the node's own settings.

    Raise ValueError naming the parameter when a read-only choice is not one of its own, or
    lockstep is asked for without sim time.
    """
    if controller not in CONTROLLER_NAMES:
        raise ValueError(f'controller must be one of {CONTROLLER_NAMES}, got {controller!r}')
    if trajectory not in PAPER_TRAJECTORIES and trajectory != 'setpoint':
        raise ValueError(f'trajectory must be one of {tuple(PAPER_TRAJECTORIES)} or '
                         f'setpoint, got {trajectory!r}')
    if trigger not in TRIGGERS:
        raise ValueError(f"trigger must be 'timer' or 'sample', got {trigger!r}")
    if lockstep and not use_sim_time:
        raise ValueError("lockstep needs use_sim_time: the plant's clock is the tick the "
                         'controller answers')


def law_config(controller: str, period: float, fields: Mapping[str, Any],
               filter_cutoff_hz: float, observer_horizon_s: float) -> Any:
    """
    Return the configuration of ``controller`` at the control ``period`` (s).

    It has the tunable ``fields`` (the law's or the network's own names) and the command filter; a
    controller with an observer predicts ``observer_horizon_s`` ahead when that is >= 0, else its
    own horizon. Raises :class:`fmtej_controller.laws.ControlConfigError` for settings that cannot
    work.
    """
    flat = {**fields, 'filter_cutoff_hz': filter_cutoff_hz}
    nested = nested_fields(flat)
    fuzzy = nested.pop('fuzzy', None)
    config = controller_config(controller, dt=period, **nested)
    if fuzzy:
        try:
            config = replace(config, fuzzy=replace(config.fuzzy, **fuzzy))
        except FuzzyConfigError as exc:         # refused like any law setting, by name
            raise ControlConfigError(str(exc)) from None
    if getattr(config, 'observer', None) is not None and observer_horizon_s >= 0.0:
        config = replace(config, observer=replace(config.observer, horizon_s=observer_horizon_s))
    return config


def refusal(values: Mapping[str, Any], build: Any) -> Optional[str]:
    """
    Return why a live change of parameters ``values`` ({name: value}) is refused, or None.

    Refused: a value that is not finite, or a configuration ``build()`` rejects (its
    ControlConfigError's message, which names the field).
    """
    for name, value in values.items():
        if isinstance(value, float) and not math.isfinite(value):
            return f'{name} must be finite, got {value}'
    try:
        build()
    except ControlConfigError as exc:
        return str(exc)
    return None


def controller_state_fields(message_class: Any) -> tuple[str, ...]:
    """
    Return the fields of fmtej_interfaces/ControllerState that :func:`state_row`'s values go to.

    They are in :data:`STATE_NAMES` order (the message's own order; names lower-cased where ROS
    requires it: D1 -> d1, kI_eff -> ki_eff). Raises ValueError when the message and STATE_NAMES
    disagree.
    """
    fields = tuple(f for f in message_class.get_fields_and_field_types() if f != 'header')
    if tuple(n.lower() for n in STATE_NAMES) != fields:
        raise ValueError(f'ControllerState.msg fields {fields} are not STATE_NAMES '
                         f'{STATE_NAMES} (lower-cased): rebuild fmtej_interfaces')
    return fields


def state_row(tau: float, y_des: float, y: float, now: float, commanded: bool, tick: int,
              internals: Optional[Mapping[str, Sequence[float]]]) -> list[float]:
    """
    Return the ``position`` of one ``fmtej/state`` message.

    In the order of :data:`STATE_NAMES` (NaN internals for a tick without a law step).
    """
    values = [float(tau), float(y_des), float(y), float(now), float(bool(commanded)),
              float(tick)]
    values += ([float(internals[k][0]) for k in INTERNAL_NAMES] if internals is not None
               else [math.nan] * len(INTERNAL_NAMES))
    return values
