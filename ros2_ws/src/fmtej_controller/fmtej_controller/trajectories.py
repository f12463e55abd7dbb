"""
Reference trajectories for the task coordinates, with analytic derivatives.

A trajectory is built from scalar components, each a frozen dataclass with

* ``sample(t)``: ``(value, d/dt, d2/dt2)`` at one time ``t`` (s), in plain floats from
  :mod:`math`; this is the control loop's hot path (called every control period).
* ``sample_array(t)``: the same three quantities for a numpy array of times, each an array
  of ``t``'s shape (for plots and offline analysis).
* ``initial_value()`` and ``final_value()``: the value at ``t = 0`` and the limit as
  ``t -> inf`` (``None`` where there is no limit); metrics use them as the start and end of a
  point-to-point move.
* ``to_spec()``: the plain dict that :func:`trajectory_from_spec` turns back into it.

Units: ``t`` in s; a value has the unit of its task coordinate (m for the paper's end-effector
``y``), the first derivative that unit per s, the second per s^2. Angular frequencies are in
rad/s, rates in 1/s, phases in rad.

A :class:`TaskTrajectory` stacks ``m`` components, one per task coordinate. The factories
:func:`case1`, :func:`case2` and :func:`section5` give the paper's references (eqs. 30, 29, 40).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
from typing import Any, Callable, Union

import numpy as np

__all__ = [
    'Component',
    'Constant',
    'ExponentialStep',
    'PAPER_TRAJECTORIES',
    'Sine',
    'Sum',
    'TaskTrajectory',
    'TrajectoryError',
    'Vector',
    'case1',
    'case2',
    'section5',
    'trajectory_from_spec',
]


class TrajectoryError(ValueError):
    """A trajectory definition or scenario ``trajectory:`` entry is invalid."""


def _real(where: str, value: Any) -> float:
    """Return ``value`` as a finite float, or raise :class:`TrajectoryError` saying why not."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        hint = ''
        if isinstance(value, str):
            # PyYAML (YAML 1.1) reads 1e-3 as a string; 1.0e-3 is a float.
            hint = ' (do not quote numbers; PyYAML reads 1e-3 as a string, write 1.0e-3)'
        raise TrajectoryError(
            f'{where} must be a finite real number, got {type(value).__name__} {value!r}{hint}')
    out = float(value)
    if not math.isfinite(out):
        raise TrajectoryError(f'{where} must be a finite real number, got {out!r}')
    return out


def _set_real(obj: Any, name: str) -> None:
    """Validate and normalise the field ``name`` of a frozen dataclass to a float."""
    where = f'{type(obj).__name__}.{name}'
    object.__setattr__(obj, name, _real(where, getattr(obj, name)))


@dataclass(frozen=True, slots=True)
class Constant:
    """Constant reference ``value`` (unit of the task coordinate); zero derivatives."""

    value: float

    def __post_init__(self) -> None:
        _set_real(self, 'value')

    def sample(self, t: float) -> tuple[float, float, float]:
        """Return ``(value, 0, 0)`` at time ``t`` (s)."""
        return self.value, 0.0, 0.0

    def sample_array(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return value, first and second derivative arrays of ``t``'s shape."""
        t = np.asarray(t, dtype=float)
        return np.full_like(t, self.value), np.zeros_like(t), np.zeros_like(t)

    def initial_value(self) -> float:
        """Value at ``t = 0``."""
        return self.value

    def final_value(self) -> float:
        """Limit as ``t -> inf``."""
        return self.value

    def to_spec(self) -> dict[str, Any]:
        """Plain-dict form accepted by :func:`trajectory_from_spec`."""
        return {'type': 'constant', 'value': self.value}


@dataclass(frozen=True, slots=True)
class Sine:
    """
    ``offset + amplitude * sin(omega * t + phase)``.

    :param amplitude: unit of the task coordinate (e.g. m).
    :param omega: angular frequency, rad/s (0 gives a constant).
    :param phase: rad.
    :param offset: unit of the task coordinate.
    """

    amplitude: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ('amplitude', 'omega', 'phase', 'offset'):
            _set_real(self, name)

    def sample(self, t: float) -> tuple[float, float, float]:
        """Return ``(value, d/dt, d2/dt2)`` at time ``t`` (s)."""
        a = self.amplitude
        w = self.omega
        arg = w * t + self.phase
        s = a * math.sin(arg)
        return self.offset + s, a * w * math.cos(arg), -w * w * s

    def sample_array(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return value, first and second derivative arrays of ``t``'s shape."""
        t = np.asarray(t, dtype=float)
        arg = self.omega * t + self.phase
        s = self.amplitude * np.sin(arg)
        return (self.offset + s, self.amplitude * self.omega * np.cos(arg),
                -self.omega * self.omega * s)

    def initial_value(self) -> float:
        """Value at ``t = 0``."""
        return self.offset + self.amplitude * math.sin(self.phase)

    def final_value(self) -> float | None:
        """Limit as ``t -> inf``: only exists when the sine is degenerate (a constant)."""
        if self.amplitude == 0.0:
            return self.offset
        if self.omega == 0.0:
            return self.initial_value()
        return None

    def to_spec(self) -> dict[str, Any]:
        """Plain-dict form accepted by :func:`trajectory_from_spec`."""
        return {'type': 'sine', 'amplitude': self.amplitude, 'omega': self.omega,
                'phase': self.phase, 'offset': self.offset}


@dataclass(frozen=True, slots=True)
class ExponentialStep:
    """
    First-order move ``initial + (final - initial) * (1 - exp(-rate * t))`` (eq. 29 form).

    The move starts at ``t = 0``; the formula is used as it is for any ``t``.

    :param final: end value, unit of the task coordinate.
    :param rate: 1/s, must be > 0 (the time constant is ``1 / rate``).
    :param initial: value at ``t = 0``, unit of the task coordinate.
    """

    final: float
    rate: float
    initial: float = 0.0

    def __post_init__(self) -> None:
        for name in ('final', 'rate', 'initial'):
            _set_real(self, name)
        if self.rate <= 0.0:
            raise TrajectoryError(
                f'ExponentialStep.rate must be > 0 (1/s), got {self.rate!r}; '
                'for a constant reference use a Constant')

    def sample(self, t: float) -> tuple[float, float, float]:
        """Return ``(value, d/dt, d2/dt2)`` at time ``t`` (s)."""
        r = self.rate
        g = (self.final - self.initial) * math.exp(-r * t)
        return self.final - g, r * g, -r * r * g

    def sample_array(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return value, first and second derivative arrays of ``t``'s shape."""
        t = np.asarray(t, dtype=float)
        r = self.rate
        g = (self.final - self.initial) * np.exp(-r * t)
        return self.final - g, r * g, -r * r * g

    def initial_value(self) -> float:
        """Value at ``t = 0``."""
        return self.initial

    def final_value(self) -> float:
        """Limit as ``t -> inf``."""
        return self.final

    def to_spec(self) -> dict[str, Any]:
        """Plain-dict form accepted by :func:`trajectory_from_spec`."""
        return {'type': 'exp_step', 'final': self.final, 'rate': self.rate,
                'initial': self.initial}


@dataclass(frozen=True, slots=True)
class Sum:
    """
    Sum of components, e.g. the two sines of eq. (30).

    :param parts: non-empty tuple of components (a list is converted to a tuple).
    """

    parts: tuple

    def __post_init__(self) -> None:
        parts = self.parts
        if isinstance(parts, list):
            parts = tuple(parts)
        if not isinstance(parts, tuple) or not parts:
            raise TrajectoryError(
                f'Sum.parts must be a non-empty tuple of components, got {self.parts!r}')
        for i, part in enumerate(parts):
            if not isinstance(part, _COMPONENT_TYPES):
                raise TrajectoryError(
                    f'Sum.parts[{i}] must be one of {_component_type_names()}, '
                    f'got {type(part).__name__}')
        object.__setattr__(self, 'parts', parts)

    def sample(self, t: float) -> tuple[float, float, float]:
        """Return ``(value, d/dt, d2/dt2)`` at time ``t`` (s)."""
        v = d = dd = 0.0
        for part in self.parts:
            pv, pd, pdd = part.sample(t)
            v += pv
            d += pd
            dd += pdd
        return v, d, dd

    def sample_array(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return value, first and second derivative arrays of ``t``'s shape."""
        t = np.asarray(t, dtype=float)
        v = np.zeros_like(t)
        d = np.zeros_like(t)
        dd = np.zeros_like(t)
        for part in self.parts:
            pv, pd, pdd = part.sample_array(t)
            v += pv
            d += pd
            dd += pdd
        return v, d, dd

    def initial_value(self) -> float:
        """Value at ``t = 0``."""
        return math.fsum(part.initial_value() for part in self.parts)

    def final_value(self) -> float | None:
        """Limit as ``t -> inf``; ``None`` if any part has none (cancelling parts not detected)."""
        finals = [part.final_value() for part in self.parts]
        if any(f is None for f in finals):
            return None
        return math.fsum(finals)

    def to_spec(self) -> dict[str, Any]:
        """Plain-dict form accepted by :func:`trajectory_from_spec`."""
        return {'type': 'sum', 'parts': [part.to_spec() for part in self.parts]}


_COMPONENT_TYPES = (Constant, Sine, ExponentialStep, Sum)
Component = Union[Constant, Sine, ExponentialStep, Sum]
Vector = tuple[float, ...]  # one entry per task coordinate


def _component_type_names() -> str:
    return ', '.join(cls.__name__ for cls in _COMPONENT_TYPES)


@dataclass(frozen=True, slots=True)
class TaskTrajectory:
    """
    Reference for ``m`` task coordinates, one scalar component each.

    :param components: non-empty tuple of ``m`` components, in task-coordinate order
        (a list is converted to a tuple).
    """

    components: tuple

    def __post_init__(self) -> None:
        comps = self.components
        if isinstance(comps, list):
            comps = tuple(comps)
        if not isinstance(comps, tuple) or not comps:
            raise TrajectoryError(
                'TaskTrajectory.components must be a non-empty tuple with one component per '
                f'task coordinate, got {self.components!r}')
        for i, comp in enumerate(comps):
            if not isinstance(comp, _COMPONENT_TYPES):
                raise TrajectoryError(
                    f'TaskTrajectory.components[{i}] must be one of {_component_type_names()}, '
                    f'got {type(comp).__name__}')
        object.__setattr__(self, 'components', comps)

    @property
    def dim(self) -> int:
        """Return the number of task coordinates ``m``."""
        return len(self.components)

    def sample(self, t: float) -> tuple[Vector, Vector, Vector]:
        """Return ``(x_d, x_d', x_d'')`` at time ``t`` (s), each a tuple of length ``m``."""
        comps = self.components
        if len(comps) == 1:
            # The paper's task is one coordinate: skip the transpose on the hot path.
            v, d, dd = comps[0].sample(t)
            return (v,), (d,), (dd,)
        x, xd, xdd = zip(*[c.sample(t) for c in comps])
        return x, xd, xdd

    def sample_array(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(x_d, x_d', x_d'')`` for times ``t``, each of shape ``t.shape + (m,)``."""
        t = np.asarray(t, dtype=float)
        samples = [c.sample_array(t) for c in self.components]
        return tuple(np.stack([s[k] for s in samples], axis=-1) for k in range(3))

    def initial_value(self) -> tuple[float, ...]:
        """Values at ``t = 0``, length ``m``."""
        return tuple(c.initial_value() for c in self.components)

    def final_value(self) -> tuple[float | None, ...]:
        """Limits as ``t -> inf``, length ``m``; ``None`` entries where there is none."""
        return tuple(c.final_value() for c in self.components)

    def to_spec(self) -> list[dict[str, Any]]:
        """Plain list form (one dict per coordinate) accepted by :func:`trajectory_from_spec`."""
        return [c.to_spec() for c in self.components]


def case1() -> TaskTrajectory:
    """Rig case 1, tracking: ``y_d = 0.1 sin(t) + 0.016 sin(0.2 t)`` m (eq. 30)."""
    return TaskTrajectory((Sum((Sine(0.1, 1.0), Sine(0.016, 0.2))),))


def case2() -> TaskTrajectory:
    """Rig case 2, point to point: ``y_d = 0.2 (1 - exp(-10 t))`` m (eq. 29)."""
    return TaskTrajectory((ExponentialStep(final=0.2, rate=10.0, initial=0.0),))


def section5() -> TaskTrajectory:
    """Section-5 simulation (against the neural network): ``y_d = 0.2 sin(0.5 t)`` m (eq. 40)."""
    return TaskTrajectory((Sine(0.2, 0.5),))


PAPER_TRAJECTORIES: dict[str, Callable[[], TaskTrajectory]] = {
    'case1': case1,
    'case2': case2,
    'section5': section5,
}

# type name -> (class, required keys, optional keys); 'sum' is handled on its own.
_SPEC_KEYS: dict[str, tuple[type, tuple[str, ...], tuple[str, ...]]] = {
    'constant': (Constant, ('value',), ()),
    'sine': (Sine, ('amplitude', 'omega'), ('phase', 'offset')),
    'exp_step': (ExponentialStep, ('final', 'rate'), ('initial',)),
    'sum': (Sum, ('parts',), ()),
}


def _component_from_spec(spec: Any, where: str) -> Component:
    """Build one component from its dict spec; ``where`` names it in error messages."""
    if isinstance(spec, str):
        if spec in PAPER_TRAJECTORIES:
            traj = PAPER_TRAJECTORIES[spec]()
            if traj.dim == 1:
                return traj.components[0]
        raise TrajectoryError(
            f'{where}: {spec!r} is not a one-coordinate paper trajectory; use one of '
            f'{sorted(PAPER_TRAJECTORIES)} or a dict with a "type" key')
    if not isinstance(spec, dict):
        raise TrajectoryError(
            f'{where} must be a dict with a "type" key (one of {sorted(_SPEC_KEYS)}), '
            f'got {type(spec).__name__} {spec!r}')
    if 'type' not in spec:
        raise TrajectoryError(
            f'{where} is missing the key "type"; allowed types: {sorted(_SPEC_KEYS)}')
    kind = spec['type']
    if not isinstance(kind, str) or kind not in _SPEC_KEYS:
        raise TrajectoryError(
            f'{where}.type={kind!r} is unknown; allowed types: {sorted(_SPEC_KEYS)}')
    cls, required, optional = _SPEC_KEYS[kind]
    allowed = ('type',) + required + optional
    for key in spec:
        if key not in allowed:
            raise TrajectoryError(
                f'{where}: unknown key {key!r} for type {kind!r}; allowed keys: {list(allowed)}')
    for key in required:
        if key not in spec:
            raise TrajectoryError(
                f'{where}: type {kind!r} needs the key {key!r} (required: {list(required)}, '
                f'optional: {list(optional)})')
    if kind == 'sum':
        parts = spec['parts']
        if not isinstance(parts, (list, tuple)) or not parts:
            raise TrajectoryError(
                f'{where}.parts must be a non-empty list of component dicts, got {parts!r}')
        return Sum(tuple(_component_from_spec(p, f'{where}.parts[{i}]')
                         for i, p in enumerate(parts)))
    kwargs = {key: _real(f'{where}.{key}', spec[key]) for key in required + optional
              if key in spec}
    if kind == 'exp_step' and kwargs['rate'] <= 0.0:
        raise TrajectoryError(
            f'{where}.rate must be > 0 (1/s), got {kwargs["rate"]!r}; '
            'for a constant reference use {"type": "constant", "value": ...}')
    return cls(**kwargs)


def trajectory_from_spec(spec: Any) -> TaskTrajectory:
    """
    Build a :class:`TaskTrajectory` from plain data as read from a scenario YAML.

    Accepted forms:

    * a paper trajectory name: ``'case1'``, ``'case2'`` or ``'section5'``;
    * one component dict (a one-coordinate trajectory), e.g.
      ``{'type': 'sine', 'amplitude': 0.2, 'omega': 0.5, 'phase': 0.0, 'offset': 0.0}``,
      ``{'type': 'exp_step', 'final': 0.2, 'rate': 10.0, 'initial': 0.0}``,
      ``{'type': 'constant', 'value': 0.1}`` or ``{'type': 'sum', 'parts': [...]}``
      (``phase``, ``offset`` and ``initial`` are optional and default to 0);
    * a list of such dicts (or one-coordinate paper names), one per task coordinate;
    * a :class:`TaskTrajectory`, returned as it is.

    Units as in the module docstring (m, s, rad/s, 1/s, rad).

    :raises TrajectoryError: unknown names, types or keys, missing keys, numbers that are not
        finite reals, ``rate <= 0``; the message names the offending key and what is allowed.
    """
    if isinstance(spec, TaskTrajectory):
        return spec
    if isinstance(spec, str):
        if spec not in PAPER_TRAJECTORIES:
            raise TrajectoryError(
                f'trajectory {spec!r} is unknown; paper trajectories: '
                f'{sorted(PAPER_TRAJECTORIES)}, or give a dict with a "type" key '
                f'(one of {sorted(_SPEC_KEYS)})')
        return PAPER_TRAJECTORIES[spec]()
    if isinstance(spec, dict):
        return TaskTrajectory((_component_from_spec(spec, 'trajectory'),))
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise TrajectoryError(
                'trajectory list is empty; give one component dict per task coordinate')
        return TaskTrajectory(tuple(_component_from_spec(s, f'trajectory[{i}]')
                                    for i, s in enumerate(spec)))
    raise TrajectoryError(
        f'trajectory must be a paper name ({sorted(PAPER_TRAJECTORIES)}), a component dict or '
        f'a list of component dicts, got {type(spec).__name__} {spec!r}')
