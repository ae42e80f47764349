"""The DDS settings the package's own launchers give their processes (no rclpy here)."""
from __future__ import annotations

import os
from typing import MutableMapping, Optional

from ..core.params import config_path

ONE_HOST_PROFILE = 'fastdds_one_host.xml'
_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def apply_one_host_profile(env: MutableMapping[str, str] = os.environ) -> Optional[str]:
    """Point Fast DDS at config/fastdds_one_host.xml (shared memory large enough for an
    image) in ``env``, unless a profile is already chosen there (an empty value opts out) or
    another RMW is. Must run before the process creates its first DDS participant.
    Returns the path set, or None."""
    if any(v in env for v in _PROFILE_VARS):
        return None
    if env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    path = config_path(ONE_HOST_PROFILE)
    if path is None:
        return None
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(path)
    return str(path)
