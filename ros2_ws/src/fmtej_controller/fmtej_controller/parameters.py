"""
Settings described once: dataclass fields that carry their node parameter (pure, no ROS).

A configuration dataclass (:class:`fmtej_controller.laws.LawConfig`,
:class:`fmtej_controller.faulhaber.MotorModel`) is the only place a setting's default lives. A
field made with :func:`described` also carries its description, unit, allowed range and the
name of the node parameter that sets it; :func:`parameter_specs` lists those, and
:func:`fmtej_controller.node_runner.declare_parameters` declares them on a node. That is what
generate_parameter_library does from a YAML spec on a ROS install (it has no wheel here): the
declaration, the default and the range come from one source.
"""

import dataclasses
import os
from pathlib import Path
from typing import Any, NamedTuple


ARM_PARAMETERS = (('link_lengths_m', 'lengths'), ('link_com_m', 'com'),
                  ('link_masses_kg', 'masses'), ('link_inertias_kgm2', 'inertias'))
"""The controller node's parameters of its arm model, and the
:class:`fmtej_controller.arm.PlanarArm` field each sets."""


class ParameterSpec(NamedTuple):
    """One node parameter of a configuration field."""

    name: str            # the node parameter
    field: str           # the dataclass field it sets
    default: Any         # the field's value in the configuration it was listed from
    low: float | None    # allowed range (inclusive), None: unbounded
    high: float | None
    description: str     # with the unit
    read_only: bool = False


def ros_home() -> Path:
    """Return ``$ROS_HOME``, by default ``~/.ros`` as ROS 2 has it: where nodes keep files."""
    return Path(os.environ.get('ROS_HOME') or os.path.join(os.path.expanduser('~'), '.ros'))


def described(default: Any, description: str, *, unit: str = '', low: float | None = None,
              high: float | None = None, parameter: str | None = None,
              read_only: bool = False) -> Any:
    """
    Return a dataclass field with ``default``, described for a node parameter.

    :param description: what it is (the unit is added in parentheses).
    :param low: the node's lowest accepted value, ``high`` the highest (the dataclass's own
        ``__post_init__`` still checks what it needs).
    :param parameter: the node parameter's name (default: the field's name).
    :param read_only: the node parameter is fixed once the node runs.
    """
    return dataclasses.field(default=default, metadata={
        'description': description, 'unit': unit, 'low': low, 'high': high,
        'parameter': parameter, 'read_only': read_only})


def nested_fields(fields: dict[str, Any]) -> dict[str, Any]:
    """
    Return ``{field: value}`` with the dotted fields gathered per nested configuration.

    ``{'fuzzy.L': v}`` becomes ``{'fuzzy': {'L': v}}``: the inverse of the dotted names
    :func:`parameter_specs` gives a nested configuration's fields.
    """
    out: dict[str, Any] = {}
    for name, value in fields.items():
        head, dot, tail = name.partition('.')
        if dot:
            out.setdefault(head, {})[tail] = value
        else:
            out[name] = value
    return out


def parameter_specs(config: Any) -> tuple[ParameterSpec, ...]:
    """
    Return the node parameters of a configuration, in field order.

    The configuration is an instance (its values are the defaults) or a class (the fields'
    defaults); every field made with :func:`described`, and those of a nested configuration
    (``LawConfig.fuzzy``), whose ``field`` is then dotted: ``fuzzy.L``.
    """
    out = []
    for f in dataclasses.fields(config):
        if 'description' not in f.metadata:
            nested = (getattr(config, f.name) if not isinstance(config, type)
                      else f.default_factory() if f.default_factory is not dataclasses.MISSING
                      else f.default)
            if dataclasses.is_dataclass(nested) and not isinstance(nested, type):
                out += [spec._replace(field=f'{f.name}.{spec.field}')
                        for spec in parameter_specs(nested)]
            continue
        meta = f.metadata
        default = getattr(config, f.name) if not isinstance(config, type) else f.default
        text = meta['description'] + (f' ({meta["unit"]})' if meta['unit'] else '')
        out.append(ParameterSpec(meta['parameter'] or f.name, f.name, default, meta['low'],
                                 meta['high'], text, meta['read_only']))
    return tuple(out)
