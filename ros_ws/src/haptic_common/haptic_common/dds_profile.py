"""The Fast DDS participant profile the graph's nodes use unless told otherwise (ROS-free).

``config/fastdds_profiles.xml`` (installed to ``share/haptic_common/config``) shortens the
participants' announcement period, which bounds how long a node started into a running graph
waits for discovery (the file says why; README, issue 13: restart time). Fast DDS reads the
file named by ``FASTRTPS_DEFAULT_PROFILES_FILE`` when the process creates its first
participant, so :func:`use_shipped_profile` sets that variable in the node's own process,
before ``rclpy.init``. It leaves everything as it is when the user chose a profile (that
variable, ``FASTDDS_DEFAULT_PROFILES_FILE``, or Fast DDS's ``DEFAULT_FASTRTPS_PROFILES.xml``
in the working directory) or another RMW than Fast DDS.
"""

from __future__ import annotations

import os
from pathlib import Path

from .paths import PackageFileNotFoundError, package_file

PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
"""What Fast DDS 2.x (ROS 2 Jazzy) reads."""
USER_CHOICES = (PROFILE_VARIABLE, 'FASTDDS_DEFAULT_PROFILES_FILE')
FAST_DDS_RMWS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
"""Jazzy's default RMW (RMW_IMPLEMENTATION unset) is rmw_fastrtps_cpp."""


def use_shipped_profile(environ: dict[str, str] | None = None) -> Path | None:
    """Point Fast DDS at the shipped profile, unless the user chose one or another RMW;
    returns the profile now in use, or None when nothing was changed."""
    env = os.environ if environ is None else environ
    if env.get('RMW_IMPLEMENTATION', FAST_DDS_RMWS[0]) not in FAST_DDS_RMWS:
        return None
    if any(env.get(name) for name in USER_CHOICES):
        return None
    if Path('DEFAULT_FASTRTPS_PROFILES.xml').is_file():  # Fast DDS loads it by itself
        return None
    try:
        path = package_file('haptic_common', 'config', 'fastdds_profiles.xml')
    except PackageFileNotFoundError:
        return None  # not installed with its share files: Fast DDS's defaults
    env[PROFILE_VARIABLE] = str(path)
    return path
