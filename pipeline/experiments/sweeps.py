"""The paper's Section 4 sweeps as the frames (work units) of a run.

- rotation (Sec. 4.2): ``angles`` angles evenly in [0°, 360°) about +Y, as whole-pixel rolls
  of the map (the roll nearest each angle; the exact angle is recorded in ``angle``);
- viewpoint (Sec. 4.4): ``views`` seeded random orbit views (``renderers.orbit_views``);
- samples (Sec. 4.5): one cell per light count N;
- materials (Sec. 4.1): diffuse and the 12 Phong settings of Table 1 on the ball.
"""

from __future__ import annotations

from typing import Sequence

import torch

from pipeline.core.envmap import degrees_for_roll, roll_pixels_for_degrees
from pipeline.core.errors import EnvstrataError

from .spec import Frame

SWEEPS = ("rotation", "viewpoint", "samples", "materials")
#: The column each sweep's curves are plotted against.
X_COLUMNS = {"rotation": "angle", "viewpoint": "view", "samples": "n", "materials": "material"}


def n_values(text: str) -> list[int]:
    """The light counts of ``START:STOP:STEP`` (inclusive), e.g. ``80:400:20``."""
    try:
        start, stop, step = (int(v) for v in text.split(":"))
    except ValueError:
        raise EnvstrataError(f"--n-range must be START:STOP:STEP, got {text!r}") from None
    if start < 1 or step < 1 or stop < start:
        raise EnvstrataError(f"--n-range {text!r}: need 1 <= START <= STOP and STEP >= 1")
    return list(range(start, stop + 1, step))


def sweep_frames(
    kind: str, maps: list[tuple[str, torch.Tensor]], angles: int = 36, views: int = 20, counts: Sequence[int] = ()
) -> tuple[list[Frame], str]:
    """The work units of a sweep and the column its curves are plotted against.

    Args:
        kind: one of :data:`SWEEPS`.
        maps: (name, (3, H, W) radiance) of each map swept, in order.
        angles: rotation: the number of angles over [0°, 360°).
        views: viewpoint: the number of orbit views (1 to ``views``).
        counts: samples: the light counts N.

    Returns:
        The frames, map by map, and the x column of :data:`X_COLUMNS`.
    """
    frames = []
    for map_name, radiance in maps:
        width = radiance.shape[-1]
        if kind == "rotation":
            if angles < 1:
                raise EnvstrataError("--angles must be at least 1")
            for k in range(angles):
                shift = roll_pixels_for_degrees(360.0 * k / angles, width)
                angle = degrees_for_roll(shift, width) % 360.0
                frames.append(
                    Frame(
                        f"{map_name}__rot{k:03d}",
                        lambda x=radiance, s=shift: torch.roll(x, s, dims=-1),
                        columns={"map": map_name, "angle": f"{angle:.4f}"},
                    )
                )
        elif kind == "viewpoint":
            if views < 1:
                raise EnvstrataError("--views must be at least 1")
            for view in range(1, views + 1):
                frames.append(
                    Frame(
                        f"{map_name}__view{view:03d}",
                        lambda x=radiance: x,
                        overrides={"view": view},
                        columns={"map": map_name, "view": str(view)},
                    )
                )
        elif kind == "samples":
            for n in counts:
                frames.append(
                    Frame(f"{map_name}__n{n:04d}", lambda x=radiance: x, overrides={"n": n}, columns={"map": map_name})
                )
        else:  # materials
            from renderers import table1

            for k, mat in enumerate(table1()):
                label = "diffuse" if mat.ks == 0 else f"phong ks={mat.ks:g} ns={mat.ns:g}"
                overrides = (
                    {"material": "diffuse"} if mat.ks == 0 else {"material": "phong", "ks": mat.ks, "ns": mat.ns}
                )
                frames.append(
                    Frame(
                        f"{map_name}__mat{k:02d}",
                        lambda x=radiance: x,
                        overrides=overrides,
                        columns={"map": map_name, "material": label},
                    )
                )
    return frames, X_COLUMNS[kind]
