"""envstrata's pipeline: environment maps → tone mapping → mean-shift → strata → lights.

The stable API users and scripts build on is re-exported here.
"""

from .core.envmap import (
    EnvMapBatch,
    directions,
    downsample,
    luminance,
    probe_to_equirect,
    rotate,
    rotation_matrix_y,
    solid_angles,
    total_power,
)
from .core.errors import EnvstrataError
from .core.hdr_io import load, save
from .core.lights import LightSet
from .core.sequences import load_sequence
from .core.tonemap import tone_map

__all__ = [
    "EnvMapBatch",
    "EnvstrataError",
    "LightSet",
    "directions",
    "downsample",
    "load",
    "load_sequence",
    "luminance",
    "probe_to_equirect",
    "rotate",
    "rotation_matrix_y",
    "save",
    "solid_angles",
    "tone_map",
    "total_power",
]
