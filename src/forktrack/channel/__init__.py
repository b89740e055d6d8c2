"""UWB channel profiles: per-class range/RSS curves, their YAML format and the GTEC tables.

``get_profile("gtec-2020")`` (the default), ``get_profile("gtec-2019")`` or
``get_profile("path/to/profile.yaml")``. See docs/channel.md for the profile format and the
handling of the GTEC table quirks.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path

from ..errors import ProfileError
from .gtec_tables import (
    GTEC_MIN_POWER_DBM,
    INVERT_MODES,
    RSS_SIGMA_FLOOR_DB,
    RostoaBiasTables,
    apparent_distance,
    gtec_2019_profile,
    gtec_2020_profile,
    invert_offset,
    load_rostoa_bias_tables,
    rostoa_bias,
)
from .profile import (
    CLASS_KEYS,
    CURVE_NAMES,
    FORMAT_TAG,
    FORMAT_VERSION,
    ChannelProfile,
    load_profile,
    profile_from_dict,
    profile_to_dict,
    save_profile,
)

DEFAULT_PROFILE = "gtec-2020"
_BUILTINS: dict[str, Callable[[], ChannelProfile]] = {
    "gtec-2020": gtec_2020_profile,
    "gtec-2019": gtec_2019_profile,
}


def builtin_profile_names() -> tuple[str, ...]:
    """Names accepted by :func:`get_profile` besides file paths (the first is the default)."""
    return tuple(_BUILTINS)


@functools.cache
def _builtin(name: str) -> ChannelProfile:
    return _BUILTINS[name]()


def get_profile(name_or_path: str | os.PathLike = DEFAULT_PROFILE) -> ChannelProfile:
    """A built-in profile by name (built once from the shipped tables, cached, immutable) or a
    profile YAML file by path (read on every call). Otherwise ProfileError listing the names."""
    key = os.fspath(name_or_path)
    if key in _BUILTINS:
        return _builtin(key)
    if Path(key).is_file():
        return load_profile(key)
    raise ProfileError(
        f"unknown channel profile {key!r}: not a built-in name ({', '.join(_BUILTINS)}) "
        "and not an existing profile file"
    )


__all__ = [
    "CLASS_KEYS",
    "CURVE_NAMES",
    "DEFAULT_PROFILE",
    "FORMAT_TAG",
    "FORMAT_VERSION",
    "GTEC_MIN_POWER_DBM",
    "INVERT_MODES",
    "RSS_SIGMA_FLOOR_DB",
    "ChannelProfile",
    "RostoaBiasTables",
    "apparent_distance",
    "builtin_profile_names",
    "get_profile",
    "gtec_2019_profile",
    "gtec_2020_profile",
    "invert_offset",
    "load_profile",
    "load_rostoa_bias_tables",
    "profile_from_dict",
    "profile_to_dict",
    "rostoa_bias",
    "save_profile",
]
