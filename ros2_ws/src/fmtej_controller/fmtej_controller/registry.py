"""
Every controller by name: the paper's laws and the neural-network baseline of section 5.

The runner, the benchmarks and (later) the controller node build controllers only through
:func:`controller_config` and :func:`build_controller`, so a new law plugs in here once.
"""

import dataclasses
from typing import Any, TYPE_CHECKING

from fmtej_controller.arm import PlanarArm
from fmtej_controller.laws import (ControlConfigError, law_config, LAW_NAMES, LawConfig,
                                   TaskSpaceController, VARIANT_NAMES)

if TYPE_CHECKING:
    from fmtej_controller.ann import AdaptiveNeuralController, AnnConfig

CONTROLLER_NAMES = LAW_NAMES + VARIANT_NAMES + ('ann',)
"""The paper's six laws, the fuzzy MTEJ as the rig runs it (``fmtej_rig``), then the adaptive
neural-network baseline (``ann``)."""

SHARED_FIELDS = frozenset({'torque_limit', 'filter_cutoff_hz', 'jacobian', 'ja_min', 'dt'})
"""Configuration fields every controller has, with the same meaning (the actuation step)."""


def _ann():
    from fmtej_controller import ann   # numpy networks: loaded only when asked for
    return ann


def config_class(name: str) -> 'type[LawConfig] | type[AnnConfig]':
    """Return the configuration dataclass of controller ``name``."""
    if name == 'ann':
        return _ann().AnnConfig
    if name in LAW_NAMES + VARIANT_NAMES:
        return LawConfig
    raise ControlConfigError(f'unknown controller {name!r}; choose from {CONTROLLER_NAMES}')


def config_fields(name: str) -> set[str]:
    """Names of the configuration fields of controller ``name``."""
    return {f.name for f in dataclasses.fields(config_class(name)) if f.init}


def controller_config(name: str, **overrides: Any) -> Any:
    """Return the configuration of a named controller with the paper's values, plus overrides."""
    if config_class(name) is LawConfig:
        return law_config(name, **overrides)
    return _ann().ann_config(**overrides)


def build_controller(arm: PlanarArm, config: 'LawConfig | AnnConfig'
                     ) -> 'TaskSpaceController | AdaptiveNeuralController':
    """Build a controller object (``reset()``, ``compute(q, qd, reference)``) for ``config``."""
    if isinstance(config, LawConfig):
        return TaskSpaceController(arm, config)
    ann = _ann()
    if isinstance(config, ann.AnnConfig):
        return ann.AdaptiveNeuralController(arm, config)
    raise ControlConfigError(f'no controller takes a {type(config).__name__}')
