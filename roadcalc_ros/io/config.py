"""Configuration files: vehicles (with `base:` overlays), tire surrogate, tire, node parameters.

The core takes plain dicts; this module finds, reads and merges the YAML files, and reports
bad input as :class:`ConfigError` naming the file and the key.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "ConfigError",
    "config_dir",
    "load_yaml",
    "merge",
    "load_vehicle",
    "vehicle_names",
    "load_surrogate",
    "load_config_file",
]


class ConfigError(ValueError):
    """A configuration file is missing, unreadable or holds a bad value (file and key named)."""


def config_dir() -> Path:
    """Directory of the shipped configuration.

    The source tree's ``config/`` when running from a checkout, else the installed
    ``<prefix>/share/roadcalc_ros/config`` (CMake installs it there).
    """
    env = os.environ.get("ROADCALC_CONFIG_DIR")
    candidates = []
    if env:
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[2] / "config")
    candidates.append(Path(sys.prefix) / "share" / "roadcalc_ros" / "config")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "roadcalc_ros" / "config")
    for c in candidates:
        if (c / "vehicles").is_dir() or (c / "surrogate.yaml").is_file():
            return c
    raise ConfigError(
        "roadcalc_ros configuration directory not found (looked in: "
        + ", ".join(str(c) for c in candidates) + "); set ROADCALC_CONFIG_DIR"
    )


def load_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML mapping; ConfigError with the file name on any failure."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: configuration file not found")
    try:
        with p.open("r", encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{p}{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at the top level, found {type(data).__name__}")
    return data


def merge(base: dict[str, Any], overlay: dict[str, Any]) -> dict[str, Any]:
    """Recursive merge: mappings merge key by key, anything else in ``overlay`` replaces."""
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def _resolve_named(name_or_path: str, folder: Path, what: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or os.sep in str(name_or_path) or p.is_file():
        return p
    candidate = folder / f"{name_or_path}.yaml"
    if not candidate.is_file():
        known = sorted(f.stem for f in folder.glob("*.yaml")) if folder.is_dir() else []
        raise ConfigError(
            f"unknown {what} {name_or_path!r}: no {candidate} (known: {', '.join(known) or 'none'})"
        )
    return candidate


def vehicle_names() -> list[str]:
    """Names of the shipped vehicles (``config/vehicles/*.yaml``)."""
    return sorted(f.stem for f in (config_dir() / "vehicles").glob("*.yaml"))


def load_vehicle(name_or_path: str, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Vehicle parameters as a merged dict.

    ``name_or_path`` is a name from ``config/vehicles`` (``ref``, ``var1``, ...) or a YAML path.
    A file may name a ``base`` (a name or a path relative to the file); its keys override the
    base's recursively. The returned dict has ``name`` set and no ``base`` key.
    """
    path = _resolve_named(name_or_path, config_dir() / "vehicles", "vehicle").resolve()
    if path in _seen:
        chain = " -> ".join(str(s) for s in (*_seen, path))
        raise ConfigError(f"{path}: circular 'base' chain: {chain}")
    data = load_yaml(path)
    own_name = data.get("name", path.stem)
    base = data.pop("base", None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"{path}: key 'base' must be a vehicle name or path, got {base!r}")
        base_ref = base
        if base.endswith((".yaml", ".yml")) and not Path(base).is_absolute():
            base_ref = str(path.parent / base)
        elif not base.endswith((".yaml", ".yml")) and (path.parent / f"{base}.yaml").is_file():
            base_ref = str(path.parent / f"{base}.yaml")
        data = merge(load_vehicle(base_ref, (*_seen, path)), data)
    data["name"] = own_name
    return data


def load_surrogate(path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The tire-surrogate configuration (DESIGN.md ``surrogate:`` block, optional ``wheels:``,
    optional ``model:``: ``diagonal`` (default), ``nonlinear`` or any registered model, and
    that model's blocks), checked by building the model (errors name the file and key)."""
    p = Path(path) if path is not None else config_dir() / "surrogate.yaml"
    data = load_yaml(p)
    from roadcalc_ros.core.models.surrogates import model_name, registered
    try:
        needs_block = registered()[model_name(data)].diagonal_block
    except ValueError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    if needs_block and ("surrogate" not in data or not isinstance(data["surrogate"], dict)):
        raise ConfigError(f"{p}: missing mapping 'surrogate' (keys mass, k_body, d_body, k_road, hub_mass)")
    wheels = data.get("wheels", {}) or {}
    if not isinstance(wheels, dict):
        raise ConfigError(f"{p}: 'wheels' must map wheel names to overrides")
    for w in wheels:
        if w not in ("fl", "fr", "rl", "rr"):
            raise ConfigError(f"{p}: wheels.{w}: unknown wheel (expected fl, fr, rl, rr)")
    # the model (optional top-level `model:`, core.models.surrogates) and its parameters
    from roadcalc_ros.core.models.surrogates import from_config
    try:
        from_config(data)
    except ValueError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    data["_source"] = str(p)
    return data


def load_config_file(name: str) -> dict[str, Any]:
    """A shipped configuration file by name (e.g. ``tire.yaml``)."""
    return load_yaml(config_dir() / name)
