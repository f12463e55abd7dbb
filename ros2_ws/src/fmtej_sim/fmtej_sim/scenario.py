"""
Scenarios: plant, controller settings, trajectory, initial state, timing.

A scenario is written as a mapping with the keys of :data:`SCENARIO_KEYS` (documented with
units in docs/scenarios.md). The built-ins reproduce the paper's cases; a YAML file may name one
of them under ``base`` and override what differs. ``--set dotted.key=value`` overrides work on
the same mapping, so every field is reachable from the command line. Unknown keys are errors: a
typo must never silently run the default.

:func:`parse` reads the mapping once, at the edge, into a :class:`Scenario`: the built plant
parameters, trajectory, initial state, controller configurations and metric options, every
field checked (with the field's name and allowed range in the error) before anything runs.
Everything that runs a scenario takes that object.
"""

import copy
import dataclasses
import json
import math
from pathlib import Path
import re
from typing import Any, Mapping, Sequence

from fmtej_controller.arm import PlanarArm
from fmtej_controller.fuzzy import breakpoints_for_reading, FuzzyParams
from fmtej_controller.laws import DEFAULT_FUZZY_READING, LAW_NAMES, LawConfig, VARIANT_NAMES
from fmtej_controller.metrics import check_metric_options, MetricsError
from fmtej_controller.observer import ObserverConfig
from fmtej_controller.registry import (build_controller, config_class, config_fields,
                                       controller_config, CONTROLLER_NAMES, SHARED_FIELDS)
from fmtej_controller.trajectories import TaskTrajectory, trajectory_from_spec
from fmtej_sim.plant import PlantParams
from fmtej_sim.presets import build_plant, loop_preset, preset_dict, preset_names
import yaml


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message names the key and what is allowed."""


PAPER_INITIAL_Q = [-0.68, 1.57]   # rad, section 4 (both cases start at rest)

SCENARIO_KEYS = {
    'name': 'label used in titles and summaries',
    'description': 'free text',
    'base': 'name of a built-in scenario this one starts from (files only)',
    'plant': 'preset name, or a mapping {preset: NAME, loop: LOOP, <PlantParams field>: value, '
             'arm: {...}}',
    'controller': 'LawConfig overrides applied to every controller (kp, kd, ki, e_max, ...)',
    'controller_overrides': 'mapping controller name -> LawConfig overrides for that one',
    'controllers': 'controllers run when --controller is not given (a non-empty list of '
                   "names; all: the paper's six laws and fmtej_rig)",
    'trajectory': 'paper name (case1, case2, section5) or a trajectory spec',
    'initial_state': '{q: [rad...], qd: [rad/s...]} or {end_effector: [x, y], branch: +1|-1}',
    'control_period': 'controller period dt (s)',
    'duration': 'simulated time (s)',
    'seed': 'seed of the measurement noise (an integer >= 0)',
    'metrics': '{transient_s, final_window_s, settle_band_percent, settle_band_abs_m, '
               'torque_window_s}',
}

METRIC_OPTIONS = {'transient_s': 1.0, 'final_window_s': 2.0, 'settle_band_percent': 2.0,
                  'settle_band_abs_m': 0.001, 'torque_window_s': 10.0}

_COMMON = {
    'controller': {},
    'controller_overrides': {},
    'controllers': list(LAW_NAMES),
    'control_period': 0.001,
    'seed': 0,
    'metrics': {},
}

BUILTIN = {
    'case1': dict(_COMMON, name='case1', plant='rig', trajectory='case1', duration=20.0,
                  description='Paper case 1: tracking y_d = 0.1 sin t + 0.016 sin 0.2t (eq. 30) '
                              'on the rig-like arm from q = (-0.68, 1.57) at rest',
                  initial_state={'q': PAPER_INITIAL_Q, 'qd': [0.0, 0.0]}),
    'case2': dict(_COMMON, name='case2', plant='rig', trajectory='case2', duration=30.0,
                  description='Paper case 2: point to point y_d = 0.2 (1 - exp(-10 t)) (eq. 29) '
                              'on the rig-like arm from q = (-0.68, 1.57) at rest',
                  initial_state={'q': PAPER_INITIAL_Q, 'qd': [0.0, 0.0]}),
    'section5': dict(_COMMON, name='section5', plant='table5', trajectory='section5',
                     duration=20.0,
                     description='Paper section 5: y_d = 0.2 sin 0.5t (eq. 40) on the Table-5 arm '
                                 'from rest with the end-effector at (0.55, 0.1)',
                     initial_state={'end_effector': [0.55, 0.1], 'branch': 1}),
}

_FUZZY_FIELDS = {f.name for f in dataclasses.fields(FuzzyParams)}
_OBSERVER_FIELDS = {f.name for f in dataclasses.fields(ObserverConfig)}

REPLACED_KEYS = ('initial_state', 'trajectory')
"""Keys whose value a file replaces whole instead of merging into the base's: each has
alternative forms (``q``/``qd`` or ``end_effector``/``branch``; a name or a spec), and a merge
would mix the base's form with the new one."""

MEMORY_PER_STEP_B = 2000
"""Memory one control step of an offline run needs at its peak (bytes): the loop's logs (0.85
to 1.13 kB per step, measured with tracemalloc over 4-8 s runs of fmtej, fmtej_rig and ann)
plus the rows of the time-series CSV being written (about 0.85 kB more). A run that would need
more than the memory available is refused before it starts."""


class _Loader(yaml.SafeLoader):
    """
    YAML as a scenario reads it: ``1e-3`` and ``2.0e9`` are floats too (YAML 1.2).

    PyYAML's YAML 1.1 rules read them as strings, so ``--set controller.kp=1e3`` failed with a type
    error about a string.
    """


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'), list('-+0123456789'))


def load_yaml(text: str, where: str) -> Any:
    """
    Plain data from YAML ``text``.

    A syntax error is a ScenarioError naming ``where`` and the line and column.
    """
    try:
        return yaml.load(text, Loader=_Loader)     # a SafeLoader: plain data only
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' (line {mark.line + 1}, column {mark.column + 1})' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ScenarioError(f'{where}: not valid YAML{at}: {problem}') from None


def builtin_names() -> tuple[str, ...]:
    return tuple(BUILTIN)


def load_scenario(name_or_path: str) -> dict[str, Any]:
    """Return the scenario mapping for a built-in name or a YAML file path, fully validated."""
    if name_or_path in BUILTIN:
        scenario = copy.deepcopy(BUILTIN[name_or_path])
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ScenarioError(f'no built-in scenario or file {name_or_path!r}; built-ins: '
                                f'{builtin_names()}')
        data = load_yaml(path.read_text(encoding='utf-8'), str(path)) or {}
        if not isinstance(data, dict):
            raise ScenarioError(f'{path}: a scenario file must hold a mapping')
        base = data.pop('base', None)
        if base is not None and base not in BUILTIN:
            raise ScenarioError(f'{path}: base {base!r} is not a built-in; use {builtin_names()}')
        scenario = copy.deepcopy(BUILTIN[base]) if base else dict(_COMMON)
        _check_keys(data, SCENARIO_KEYS, str(path))
        scenario = _merge(scenario, data)
        scenario.setdefault('name', path.stem)
    parse(scenario)
    return scenario


def _merge(base, override):
    out = copy.deepcopy(base)
    for key, value in override.items():
        if (isinstance(value, dict) and isinstance(out.get(key), dict)
                and key not in REPLACED_KEYS):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _check_keys(mapping, known, where):
    unknown = sorted(set(mapping) - set(known))
    if unknown:
        raise ScenarioError(f'{where}: unknown key(s) {unknown}; known keys: {sorted(known)}')


def apply_override(scenario: dict[str, Any], assignment: str) -> None:
    """Apply one ``dotted.key=value`` override (value parsed as YAML) in place."""
    if '=' not in assignment:
        raise ScenarioError(f'--set needs dotted.key=value, got {assignment!r}')
    key, _, text = assignment.partition('=')
    path = key.strip().split('.')
    value = load_yaml(text, f'--set {key}: value {text!r}')
    if path[0] not in SCENARIO_KEYS or path[0] == 'base':
        raise ScenarioError(f'--set {key}: unknown key {path[0]!r}; known: '
                            f'{sorted(set(SCENARIO_KEYS) - {"base"})}')
    if path[0] == 'plant' and len(path) > 1 and isinstance(scenario.get('plant'), str):
        scenario['plant'] = {'preset': scenario['plant']}
    if path[0] == 'initial_state' and len(path) == 2 and isinstance(
            scenario.get('initial_state'), dict):
        # One form or the other: setting q drops an end-effector start, and the reverse.
        for drop in {'q': ('end_effector', 'branch'), 'qd': ('end_effector', 'branch'),
                     'end_effector': ('q', 'qd'), 'branch': ('q', 'qd')}.get(path[1], ()):
            scenario['initial_state'].pop(drop, None)
    node = scenario
    for part in path[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ScenarioError(f'--set {key}: {part!r} is not a mapping')
    node[path[-1]] = value


def plant_fields(scenario: Mapping[str, Any]) -> dict[str, Any]:
    """Return the PlantParams field dict of the scenario's plant (preset plus overrides)."""
    spec = scenario['plant']
    if isinstance(spec, str):
        spec = {'preset': spec}
    if not isinstance(spec, dict) or 'preset' not in spec:
        raise ScenarioError(f'plant must be a preset name {preset_names()} or a mapping with '
                            "a 'preset' key")
    spec = dict(spec)
    fields = preset_dict(spec.pop('preset'))
    loop = spec.pop('loop', None)
    if loop is not None:
        fields.update(loop_preset(str(loop)))      # then single timing fields may override
    arm = spec.pop('arm', {})
    if not isinstance(arm, dict):
        raise ScenarioError('plant.arm must be a mapping of arm fields')
    fields['arm'].update(arm)
    fields.update(spec)
    return fields


def controller_config_for(scenario: Mapping[str, Any], name: str, plant: PlantParams) -> Any:
    """
    Return the configuration of controller ``name`` in this scenario (preset < common < specific).

    ``controller`` holds settings of the paper's laws (LawConfig fields); the neural-network
    baseline takes from it only the fields every controller shares (torque limit, command
    filter, Jacobian, ja_min). ``controller_overrides.<name>`` holds that controller's own.
    Unknown keys are errors in both.
    """
    if name not in CONTROLLER_NAMES:
        raise ScenarioError(f'unknown controller {name!r}; choose from {CONTROLLER_NAMES} or all')
    fields = config_fields(name)
    common = dict(scenario.get('controller') or {})
    law_fields = config_fields('fmtej') | {'l_reading'}
    unknown = sorted(set(common) - law_fields)
    if unknown:
        raise ScenarioError(f'controller: unknown key(s) {unknown}; known: '
                            f'{sorted(law_fields - {"law", "dt"})}')
    if config_class(name) is not LawConfig:
        common = {k: v for k, v in common.items() if k in SHARED_FIELDS}
    overrides = common
    specific = dict((scenario.get('controller_overrides') or {}).get(name, {}))
    unknown = sorted(set(specific) - fields - ({'l_reading'} if 'fuzzy' in fields else set()))
    if unknown:
        raise ScenarioError(f'controller_overrides.{name}: unknown key(s) {unknown}; known: '
                            f'{sorted(fields - {"law", "dt"})}')
    overrides.update(specific)
    for key in ('law', 'dt'):
        if key in overrides:
            raise ScenarioError(f'controller.{key} is set by the controller name and '
                                'control_period, not by an override')
    if 'fuzzy' in fields:
        fuzzy = dict(overrides.pop('fuzzy', None) or {})
        reading = overrides.pop('l_reading', None)
        if fuzzy or reading is not None:
            # Start from the breakpoints of the chosen (or the default) reading.
            base = (DEFAULT_FUZZY_READING if reading is None
                    else breakpoints_for_reading(str(reading)))
            fuzzy = dict(base, **fuzzy)
        unknown = sorted(set(fuzzy) - _FUZZY_FIELDS)
        if unknown:
            raise ScenarioError(f'controller.fuzzy: unknown key(s) {unknown}; known: '
                                f'{sorted(_FUZZY_FIELDS)}')
        if fuzzy:
            fuzzy_args: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                          for k, v in fuzzy.items()}
            overrides['fuzzy'] = FuzzyParams(**fuzzy_args)
    if 'observer' in overrides:
        overrides['observer'] = _observer_config(name, overrides['observer'])
    overrides.setdefault('torque_limit', min(plant.torque_limit))
    overrides['dt'] = float(scenario['control_period'])
    return controller_config(name, **overrides)


def _observer_config(name, spec):
    """
    ``controller.observer``: null (no observer) or a mapping of ObserverConfig fields.

    The mapping's fields apply over the controller's own observer (or the defaults, for a law that
    has none).
    """
    if spec is None or isinstance(spec, ObserverConfig):
        return spec
    if not isinstance(spec, dict):
        raise ScenarioError(f'controller.observer must be null or a mapping of '
                            f'{sorted(_OBSERVER_FIELDS)}, got {spec!r}')
    unknown = sorted(set(spec) - _OBSERVER_FIELDS)
    if unknown:
        raise ScenarioError(f'controller.observer: unknown key(s) {unknown}; known: '
                            f'{sorted(_OBSERVER_FIELDS)}')
    base = controller_config(name).observer or ObserverConfig()
    return dataclasses.replace(base, **spec)


def initial_state(scenario: Mapping[str, Any],
                  arm: PlanarArm) -> tuple[list[float], list[float]]:
    """
    Return the (q0, qd0) lists from the scenario's ``initial_state``.

    It uses IK for an end-effector start.
    """
    spec = scenario['initial_state']
    if not isinstance(spec, dict):
        raise ScenarioError('initial_state must be a mapping')
    if 'q' in spec:
        _check_keys(spec, {'q', 'qd'}, 'initial_state')
        q = [float(v) for v in spec['q']]
        qd = [float(v) for v in spec.get('qd', [0.0] * arm.n)]
    elif 'end_effector' in spec:
        _check_keys(spec, {'end_effector', 'branch'}, 'initial_state')
        if arm.n != 2:
            raise ScenarioError('initial_state.end_effector needs a 2-link arm; give q instead')
        x, y = (float(v) for v in spec['end_effector'])
        q = two_link_inverse_kinematics(arm.lengths, x, y, int(spec.get('branch', 1)))
        qd = [0.0, 0.0]
    else:
        raise ScenarioError("initial_state needs 'q' (and 'qd') or 'end_effector'")
    if len(q) != arm.n or len(qd) != arm.n:
        raise ScenarioError(f'initial_state needs {arm.n} angles and rates')
    for key, values in (('q', q), ('qd', qd)):
        if not all(math.isfinite(v) for v in values):
            raise ScenarioError(f'initial_state.{key} must be finite numbers, got {values}')
    return q, qd


def two_link_inverse_kinematics(lengths: Sequence[float], x: float, y: float,
                                branch: int = 1) -> list[float]:
    """Joint angles of a 2-link arm reaching (x, y); branch +1 gives q2 > 0, -1 gives q2 < 0."""
    l1, l2 = lengths
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ScenarioError(f'end-effector ({x}, {y}) is out of reach of links {lengths}')
    if branch not in (1, -1):
        raise ScenarioError('initial_state.branch must be +1 or -1')
    q2 = branch * math.acos(c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return [q1, q2]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """
    A scenario read once by :func:`parse`: every field checked and built.

    :param source: the mapping it was parsed from (plain data: what a graph hands its nodes).
    """

    name: str
    description: str
    plant: PlantParams
    trajectory: TaskTrajectory
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    controllers: tuple[str, ...]
    configs: Mapping[str, Any]
    control_period: float
    duration: float
    seed: int
    metrics: Mapping[str, float]
    source: Mapping[str, Any]

    @property
    def plant_label(self) -> str:
        """Return the plant as the scenario names it: a preset, or its mapping as JSON."""
        plant = self.source['plant']
        return plant if isinstance(plant, str) else json.dumps(plant, sort_keys=True)

    def config(self, name: str) -> Any:
        """
        Return the configuration of controller ``name`` in this scenario.

        Those of :attr:`controllers` were built by :func:`parse`; another is built now.
        """
        if name in self.configs:
            return self.configs[name]
        return _converted(lambda: controller_config_for(self.source, name, self.plant))

    def controller(self, name: str) -> Any:
        """Return a fresh controller object of ``name`` for this scenario's arm."""
        return build_controller(self.plant.arm, self.config(name))

    def __reduce__(self):
        # Pickled as its source and parsed again (for a worker process): the arm model holds
        # generated functions, which do not pickle.
        return parse, (copy.deepcopy(dict(self.source)),)


def controller_names(names: Any) -> tuple[str, ...]:
    """
    Return the controller names of a list, ``all`` expanded to the paper's six laws and fmtej_rig.

    The list's other names follow them; an empty list or an unknown name is a ScenarioError.
    """
    if isinstance(names, str) or not isinstance(names, (list, tuple)) or not names:
        raise ScenarioError(f'controllers must be a non-empty list of {CONTROLLER_NAMES} or '
                            f'all, got {names!r}')
    if 'all' in names:
        names = list(LAW_NAMES + VARIANT_NAMES) + [n for n in names if n != 'all']
    for name in names:
        if name not in CONTROLLER_NAMES:
            raise ScenarioError(f'unknown controller {name!r}; choose from '
                                f'{CONTROLLER_NAMES} or all')
    return tuple(dict.fromkeys(names))


def _converted(build):
    """``build()``, with a constructor's ValueError or TypeError as a ScenarioError."""
    try:
        return build()
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:
        raise ScenarioError(str(exc)) from None


def available_memory_b() -> int | None:
    """Return MemAvailable of /proc/meminfo in bytes, or None where there is none."""
    try:
        with open('/proc/meminfo', encoding='ascii') as handle:
            for line in handle:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def parse(scenario: Mapping[str, Any]) -> Scenario:
    """
    Return the :class:`Scenario` of a mapping, before anything is simulated.

    A bad mapping is a ScenarioError naming the first bad field (and what it allows).
    """
    _check_keys(scenario, SCENARIO_KEYS, 'scenario')
    for key in ('plant', 'trajectory', 'initial_state', 'control_period', 'duration'):
        if key not in scenario:
            raise ScenarioError(f'scenario is missing {key!r} ({SCENARIO_KEYS[key]})')
    for key in ('control_period', 'duration'):
        value = scenario[key]
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or value <= 0):
            raise ScenarioError(f'{key} must be a positive number of seconds, got {value!r}')
    dt, duration = float(scenario['control_period']), float(scenario['duration'])
    if duration < 2 * dt:
        raise ScenarioError('duration must cover at least two control periods')
    seed = scenario.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f'seed must be an integer >= 0, got {seed!r}')
    names = controller_names(scenario.get('controllers', list(LAW_NAMES)))
    metrics = scenario.get('metrics') or {}
    if not isinstance(metrics, dict):
        raise ScenarioError(f'metrics must be a mapping of {sorted(METRIC_OPTIONS)}')
    _check_keys(metrics, METRIC_OPTIONS, 'metrics')
    options = dict(METRIC_OPTIONS, **metrics)
    steps = int(round(duration / dt))
    try:
        # The time series spans steps - 1 periods: the metric windows must fit in that.
        check_metric_options((steps - 1) * dt, **options)
    except MetricsError as exc:
        raise ScenarioError(f'metrics (duration {duration:g} s): {exc}') from None
    available, need = available_memory_b(), steps * MEMORY_PER_STEP_B
    if available is not None and need > available:
        raise ScenarioError(
            f'duration {duration:g} s at control_period {dt:g} s is {steps} steps, about '
            f'{need / 1e9:.3g} GB of time series; this machine has {available / 1e9:.3g} GB '
            'available: shorten duration or lengthen control_period')
    plant = _converted(lambda: build_plant(plant_fields(scenario)))
    trajectory = _converted(lambda: trajectory_from_spec(scenario['trajectory']))
    if trajectory.dim != plant.arm.m:
        raise ScenarioError(f'the trajectory has {trajectory.dim} coordinates but the arm '
                            f'controls {plant.arm.m} ({", ".join(plant.arm.task)})')
    q0, qd0 = _converted(lambda: initial_state(scenario, plant.arm))
    configs = {name: _converted(lambda: controller_config_for(scenario, name, plant))
               for name in names}
    return Scenario(name=str(scenario.get('name', 'scenario')),
                    description=str(scenario.get('description', '')), plant=plant,
                    trajectory=trajectory, q0=tuple(q0), qd0=tuple(qd0), controllers=names,
                    configs=configs, control_period=dt, duration=duration, seed=seed,
                    metrics=options, source=copy.deepcopy(dict(scenario)))
