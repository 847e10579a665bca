"""The campaign specification (DESIGN.md, Command line: ``campaign``) read and checked.

.. code-block:: yaml

   campaign:
     reference: {vehicle: ref, surrogate: config/surrogate.yaml}  # the car that drove the events
     events:                                                      # its recorded drives
       - {name: belgian, bag: drives/ref_belgian, repeats: 200}   # repeats: passes in the schedule
       - name: pothole
         bag: drives/ref_pothole
         repeats: 50
         speed: 30                       # optional: driver target speed [km/h] (drives without
                                         # /truth/info; default: from the bag)
         validation: {var1: drives/var1_pothole}   # optional: measured drives of variants
     variants: [var1, var2, path/to/car.yaml]
     metrics: {k: 5, skip: 0.5}          # Basquin exponent; start transient left out [s]

Where DESIGN.md is silent: ``validation`` maps a variant's name to a measured drive of that
variant on the event's road (the report compares prediction and measurement, with the baseline of
the reference's loads reused); ``speed`` as in ``roadcalc invert --speed``; ``metrics.skip``
(default 0.5 s: the unguided variants' start transient). A variant is a name in
``config/vehicles`` or a vehicle YAML (the file's stem names it in the outputs); names must be
unique and differ from the reference's. Relative paths resolve from the spec's folder,
then the working directory, then the package (``config/...``). Every bad value is a
:class:`~roadcalc_ros.io.config.ConfigError` naming the file and the key.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from roadcalc_ros.io.config import ConfigError, config_dir, load_surrogate, load_vehicle, load_yaml

__all__ = ["Vehicle", "Event", "Campaign", "load_campaign"]

_NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


@dataclass(frozen=True)
class Vehicle:
    name: str
    source: str                  # what the spec said (name or path)
    params: dict                 # merged parameters (io.config.load_vehicle)


@dataclass(frozen=True)
class Event:
    name: str
    bag: Path
    repeats: float
    speed_kmh: float | None = None
    validation: dict = field(default_factory=dict)   # variant name -> measured bag (Path)


@dataclass(frozen=True)
class Campaign:
    path: Path
    reference: Vehicle
    surrogate: dict              # surrogate configuration (io.config.load_surrogate, no _source)
    surrogate_source: str
    events: tuple
    variants: tuple
    k: float = 5.0
    skip: float = 0.5

    @property
    def vehicles(self) -> tuple:
        """Reference first, then the variants (order of the outputs)."""
        return (self.reference, *self.variants)


def _resolve(spec_dir: Path, value: str, where: str, *, kind: str) -> Path:
    p = Path(value).expanduser()
    cands = [p] if p.is_absolute() else [spec_dir / p, Path.cwd() / p,
                                         config_dir().parent / p]
    for c in cands:
        if c.exists():
            return c.resolve()
    raise ConfigError(f"{where}: {kind} {value!r} not found (looked in: "
                      + ", ".join(str(c) for c in cands) + ")")


def _vehicle(spec_dir: Path, value, where: str) -> Vehicle:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where}: expected a vehicle name or YAML path, got {value!r}")
    src = value
    if value.endswith((".yaml", ".yml")):
        src = str(_resolve(spec_dir, value, where, kind="vehicle file"))
    try:
        params = load_vehicle(src)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    name = Path(value).stem        # "var1" or the YAML file's stem
    if set(name) - _NAME_OK:
        raise ConfigError(f"{where}: vehicle name {name!r}: use letters, digits, _ - . only")
    return Vehicle(name=name, source=src, params=params)


def _number(value, where: str, *, minimum: float = 0.0, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < minimum or (strict and value <= minimum):
        rel = ">" if strict else ">="
        raise ConfigError(f"{where}: expected a finite number {rel} {minimum:g}, got {value!r}")
    return float(value)


def _check_keys(d: dict, allowed: set, where: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        raise ConfigError(f"{where}: unknown key {extra[0]!r} (allowed: {', '.join(sorted(allowed))})")


def load_campaign(path) -> Campaign:
    """Read and check a campaign YAML (module docstring); ConfigError on any bad value."""
    path = Path(path)
    data = load_yaml(path)
    root = data.get("campaign") if isinstance(data, dict) else None
    if not isinstance(root, dict):
        raise ConfigError(f"{path}: missing mapping 'campaign' (keys reference, events, variants, "
                          f"metrics)")
    _check_keys(root, {"reference", "events", "variants", "metrics"}, f"{path}: campaign")
    spec_dir = path.resolve().parent
    ref = root.get("reference", {"vehicle": "ref"})
    if not isinstance(ref, dict):
        raise ConfigError(f"{path}: campaign.reference: expected a mapping {{vehicle, surrogate}}")
    _check_keys(ref, {"vehicle", "surrogate"}, f"{path}: campaign.reference")
    reference = _vehicle(spec_dir, ref.get("vehicle", "ref"), f"{path}: campaign.reference.vehicle")
    sur_src = ref.get("surrogate")
    where = f"{path}: campaign.reference.surrogate"
    if sur_src is None:
        sur_path = config_dir() / "surrogate.yaml"
    elif isinstance(sur_src, str):
        sur_path = _resolve(spec_dir, sur_src, where, kind="surrogate file")
    else:
        raise ConfigError(f"{where}: expected a YAML path, got {sur_src!r}")
    try:
        surrogate = dict(load_surrogate(sur_path))
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    surrogate.pop("_source", None)

    variants = root.get("variants")
    if not isinstance(variants, list) or not variants:
        raise ConfigError(f"{path}: campaign.variants: expected a non-empty list of vehicles")
    vs = []
    names = {reference.name}
    for i, v in enumerate(variants):
        veh = _vehicle(spec_dir, v, f"{path}: campaign.variants[{i}]")
        if veh.name in names:
            raise ConfigError(f"{path}: campaign.variants[{i}]: vehicle name {veh.name!r} used "
                              f"twice (the reference's name counts)")
        names.add(veh.name)
        vs.append(veh)

    events = root.get("events")
    if not isinstance(events, list) or not events:
        raise ConfigError(f"{path}: campaign.events: expected a non-empty list of "
                          f"{{name, bag, repeats}}")
    evs = []
    seen = set()
    variant_names = [v.name for v in vs]
    for i, e in enumerate(events):
        where = f"{path}: campaign.events[{i}]"
        if not isinstance(e, dict):
            raise ConfigError(f"{where}: expected a mapping {{name, bag, repeats}}, got {e!r}")
        _check_keys(e, {"name", "bag", "repeats", "speed", "validation"}, where)
        for key in ("name", "bag", "repeats"):
            if key not in e:
                raise ConfigError(f"{where}: missing key {key!r}")
        name = e["name"]
        if not isinstance(name, str) or not name or set(name) - _NAME_OK:
            raise ConfigError(f"{where}.name: expected letters, digits, _ - . only, got {name!r}")
        if name in seen:
            raise ConfigError(f"{where}.name: event {name!r} named twice")
        seen.add(name)
        if not isinstance(e["bag"], str):
            raise ConfigError(f"{where}.bag: expected a bag directory path, got {e['bag']!r}")
        bag = _resolve(spec_dir, e["bag"], f"{where}.bag", kind="bag")
        repeats = _number(e["repeats"], f"{where}.repeats")
        speed = None if e.get("speed") is None else _number(e["speed"], f"{where}.speed")
        val = e.get("validation") or {}
        if not isinstance(val, dict):
            raise ConfigError(f"{where}.validation: expected a mapping variant -> measured bag")
        vmap = {}
        for vname, vbag in val.items():
            if vname not in variant_names:
                raise ConfigError(f"{where}.validation.{vname}: not one of the variants "
                                  f"({', '.join(variant_names)})")
            if not isinstance(vbag, str):
                raise ConfigError(f"{where}.validation.{vname}: expected a bag path, got {vbag!r}")
            vmap[vname] = _resolve(spec_dir, vbag, f"{where}.validation.{vname}", kind="bag")
        evs.append(Event(name=name, bag=bag, repeats=repeats, speed_kmh=speed, validation=vmap))

    metrics = root.get("metrics") or {}
    if not isinstance(metrics, dict):
        raise ConfigError(f"{path}: campaign.metrics: expected a mapping {{k, skip}}")
    _check_keys(metrics, {"k", "skip"}, f"{path}: campaign.metrics")
    k = _number(metrics.get("k", 5.0), f"{path}: campaign.metrics.k", strict=True)
    skip = _number(metrics.get("skip", 0.5), f"{path}: campaign.metrics.skip")
    return Campaign(path=path.resolve(), reference=reference, surrogate=surrogate,
                    surrogate_source=str(sur_path), events=tuple(evs), variants=tuple(vs),
                    k=k, skip=skip)
