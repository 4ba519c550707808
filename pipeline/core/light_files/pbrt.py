"""pbrt-v4 snippets of ``distant`` lights (write only)."""

from __future__ import annotations

from ..lights import LightSet
from .common import lobe_notes


def to_pbrt(lights: LightSet) -> str:
    """pbrt-v4 scene snippet: one ``LightSource "distant"`` per light.

    ``from`` is the light direction d and ``to`` the origin, so light travels along −d;
    ``L`` is the light's power (pbrt-v4's distant light delivers irradiance L·scale on a
    facing surface). Directions are in this project's world frame, +Y up; the header says so
    and gives the transform that puts them into a +Z-up scene.
    """
    lines = [
        "# envstrata: %d distant lights (%s)" % (len(lights), " ".join((lights.method or "unknown").split())),
        "# Frame: +Y up (Mitsuba 3's envmap frame). For a +Z-up scene, wrap these lines in",
        "#   AttributeBegin",
        "#   Rotate 90 1 0 0    # (x, y, z) -> (x, -z, y): this frame's +Y up becomes +Z up",
        "#   ...the LightSource lines...",
        "#   AttributeEnd",
        "# L is each light's irradiance on a facing surface (radiance x solid angle of its stratum).",
    ]
    for d, p, lobe in zip(lights.directions.cpu().tolist(), lights.power.cpu().tolist(), lobe_notes(lights)):
        if lobe:
            lines.append("# " + lobe)
        lines.append(
            'LightSource "distant" "point3 from" [ %r %r %r ] "point3 to" [ 0 0 0 ] "rgb L" [ %r %r %r ]'
            % (d[0], d[1], d[2], p[0], p[1], p[2])
        )
    return "\n".join(lines) + "\n"
