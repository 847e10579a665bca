"""The ``/roadcalc/invert`` record of an inversion output: one ``std_msgs/String`` message, JSON
(vehicle, its parameters, surrogate, driver target speed, system-A start state x0 of step 1), so
that ``roadcalc simulate`` starts system AB of the same vehicle where step 1 started (Theorem 2).
"""
from __future__ import annotations

import json

#: topic of the run's settings in the output bag
META_TOPIC = "/roadcalc/invert"
META_TYPE = "std_msgs/msg/String"


def write_meta(writer, t0: float, meta: dict) -> None:
    """``/roadcalc/invert``: one JSON message at the first sample time."""
    writer.write_samples(META_TOPIC, META_TYPE, [t0], {"data": json.dumps(meta, sort_keys=True)})


def read_meta(path) -> dict | None:
    """The JSON of ``/roadcalc/invert`` (None when the bag has none)."""
    from roadcalc_ros.io.bags import BagError, read_topic_arrays
    from roadcalc_ros.io.truth import bag_topics
    if META_TOPIC not in bag_topics(path):
        return None
    _, f = read_topic_arrays(path, META_TOPIC, msgtype=META_TYPE)
    try:
        meta = json.loads(str(f["data"][0]))
    except (ValueError, IndexError) as err:
        raise BagError(f"{path}: topic {META_TOPIC}: not one JSON object: {err}") from None
    if not isinstance(meta, dict):
        raise BagError(f"{path}: topic {META_TOPIC}: expected a JSON object")
    return meta
