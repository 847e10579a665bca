"""The suite's Fast DDS profile (``config/fastdds.xml``), chosen before ``rclpy.init``.

Fast DDS reads its default XML profile when the first participant is created: the file named
by ``FASTDDS_DEFAULT_PROFILES_FILE``, else ``DEFAULT_FASTDDS_PROFILES.xml`` in the working
directory. The shipped profile shortens a RELIABLE writer's heartbeat period from 3 s to 50 ms
(a sample a reader missed is repaired at the next heartbeat) and lifts Fast DDS's 5000-sample
limit of KEEP_ALL histories (beyond it a VOLATILE writer discards unacknowledged samples; see
the file). A user's own
profile always wins; ``ROADCALC_DDS_PROFILE=0`` or another RMW than Fast DDS leaves everything
as it is. rclpy-free.
"""
from __future__ import annotations

import os
from pathlib import Path

#: the RMW implementations that read Fast DDS XML profiles (rmw_fastrtps_cpp is Kilted's default)
FASTDDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
PROFILE_NAME = "fastdds.xml"


def profile_path() -> Path | None:
    """The shipped profile, or None when the configuration directory has none."""
    from roadcalc_ros.io.config import ConfigError, config_dir

    try:
        p = config_dir() / PROFILE_NAME
    except ConfigError:
        return None
    return p if p.is_file() else None


def use_suite_profile(environ=os.environ, cwd: str | os.PathLike | None = None) -> str | None:
    """Point ``FASTDDS_DEFAULT_PROFILES_FILE`` at the shipped profile unless the user chose
    one (that variable, a ``DEFAULT_FASTDDS_PROFILES.xml``/``DEFAULT_FASTRTPS_PROFILES.xml``
    in ``cwd``), chose another RMW, or set ``ROADCALC_DDS_PROFILE=0``. Returns the file set,
    or None when nothing was changed. Child processes inherit it."""
    if environ.get("ROADCALC_DDS_PROFILE", "1").strip() == "0":
        return None
    if environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return None
    if environ.get("RMW_IMPLEMENTATION", FASTDDS_RMWS[0]) not in FASTDDS_RMWS:
        return None
    here = Path(os.getcwd() if cwd is None else cwd)
    if any((here / n).is_file() for n in ("DEFAULT_FASTDDS_PROFILES.xml",
                                          "DEFAULT_FASTRTPS_PROFILES.xml")):
        return None
    p = profile_path()
    if p is None:
        return None
    environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(p)
    return str(p)
