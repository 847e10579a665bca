"""Tire surrogates (system B): the protocol (:mod:`.base`) and one module per model.

:func:`from_config` builds the model that a surrogate YAML names with its optional top-level
``model:`` key (``diagonal``, the paper's and the default; ``nonlinear``; any model registered
with :func:`~.base.register`). Without ``model:``, a file with a model's own block (e.g.
``nonlinear:``) selects that model.
"""
from __future__ import annotations

from typing import Mapping

from roadcalc_ros.core.models.surrogates.base import (WHEELS, CoupledTerms, DriveInversion,
                                                      Inverter, Surrogate, as_surrogate,
                                                      register, registered)
from roadcalc_ros.core.models.surrogates.diagonal import DiagonalSurrogate
from roadcalc_ros.core.models.surrogates.nonlinear import NonlinearSurrogate
from roadcalc_ros.core.models.surrogates.contact import ContactSurrogate  # noqa: E402 (issue 13)

__all__ = ["Surrogate", "Inverter", "CoupledTerms", "DriveInversion", "register", "registered",
           "as_surrogate", "from_config", "model_name", "DiagonalSurrogate", "NonlinearSurrogate",
           "ContactSurrogate",
           "DEFAULT_MODEL", "WHEELS"]

DEFAULT_MODEL = DiagonalSurrogate.name
#: top-level keys every surrogate YAML may have besides the model's own blocks
COMMON_KEYS = ("model", "surrogate", "wheels")


def model_name(config: Mapping) -> str:
    """The model a surrogate configuration selects (module docstring); ValueError naming the
    key when it is unknown or the file's blocks belong to another model."""
    if not isinstance(config, Mapping):
        raise ValueError(f"surrogate configuration: expected a mapping, got "
                         f"{type(config).__name__}")
    models = registered()
    name = config.get("model")
    if name is None:
        found = [n for n, cls in models.items() if any(b in config for b in cls.config_blocks)]
        if len(found) > 1:
            raise ValueError(f"surrogate configuration: blocks of the models {', '.join(found)}; "
                             f"say which with 'model:'")
        name = found[0] if found else DEFAULT_MODEL
    if not isinstance(name, str) or name not in models:
        raise ValueError(f"model: unknown surrogate model {name!r} (known: "
                         f"{', '.join(sorted(models))})")
    own = models[name].config_blocks
    for key in config:
        if str(key).startswith("_") or key in COMMON_KEYS or key in own:
            continue
        owner = [n for n, cls in models.items() if key in cls.config_blocks]
        hint = f" (a block of model {owner[0]!r}: set model: {owner[0]})" if owner else ""
        raise ValueError(f"{key}: not a key of the {name} surrogate{hint}")
    return name


def from_config(config: Mapping) -> Surrogate:
    """The Surrogate of a configuration (the surrogate YAML's content; module docstring)."""
    return registered()[model_name(config)].from_config(config)
