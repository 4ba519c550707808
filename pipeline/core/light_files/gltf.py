"""glTF 2.0 files of ``KHR_lights_punctual`` directional lights (needs pygltflib): written, and read back."""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..errors import EnvstrataError, first_line
from ..lights import LightSet
from .common import (
    GLTF_PACKAGE,
    export_angles_deg,
    intensity_colour,
    light_names,
    light_rotation,
    metadata,
    needs,
    payload,
)


def to_gltf(lights: LightSet):
    """A ``pygltflib.GLTF2``: one node per light, rotated so its −Z shines along −d, carrying a
    ``KHR_lights_punctual`` directional light with ``intensity`` = max(P) (lux: see the module
    docstring) and ``color`` = P / max(P); each light's ``extras`` holds its vMF sharpness (null: a
    delta) and half-power angle, the file's ``extras["envstrata"]`` the method, map and units."""
    import pygltflib

    angles = export_angles_deg(lights)
    kappa = [None] * len(lights) if lights.sharpness is None else lights.sharpness.cpu().tolist()
    nodes, defs = [], []
    for k, (name, d, p) in enumerate(
        zip(light_names(len(lights)), lights.directions.cpu().tolist(), lights.power.cpu().tolist())
    ):
        intensity, colour = intensity_colour(p)
        extras = {"half_power_angle_deg": angles[k]}
        if lights.sharpness is not None:
            extras["sharpness"] = kappa[k] if math.isfinite(kappa[k]) else None
        defs.append({"type": "directional", "name": name, "color": colour, "intensity": intensity, "extras": extras})
        nodes.append(
            pygltflib.Node(
                name=name, rotation=list(light_rotation(d)), extensions={"KHR_lights_punctual": {"light": k}}
            )
        )
    return pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator="envstrata"),
        scene=0,
        scenes=[pygltflib.Scene(name="envstrata lights", nodes=list(range(len(nodes))))],
        nodes=nodes,
        extensionsUsed=["KHR_lights_punctual"],
        extensions={"KHR_lights_punctual": {"lights": defs}},
        extras={"envstrata": metadata(lights)},
    )


def write_gltf(lights: LightSet, path: str | os.PathLike) -> None:
    """Write :func:`to_gltf` as ``.gltf`` (JSON) or ``.glb`` (binary), atomically."""
    from ..atomic import atomic_path

    path = Path(path)
    needs(GLTF_PACKAGE, path)
    gltf = to_gltf(lights)
    with atomic_path(path) as tmp:
        (gltf.save_binary if path.suffix.lower() == ".glb" else gltf.save_json)(str(tmp))


def read_gltf(path: str | os.PathLike) -> LightSet:
    """The ``KHR_lights_punctual`` directional lights of a glTF file's scene (the inverse of :func:`write_gltf`).

    A light's direction is its node's world +Z axis (node matrices or TRS, composed down the
    scene's hierarchy), its power ``intensity × color`` (the extension's defaults 1 and white). A
    point or spot light is refused. The lights' ``extras.sharpness`` give them lobes.
    """
    path = Path(path)
    pygltflib = needs(GLTF_PACKAGE, path)
    try:
        gltf = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises what its parser meets (JSON, struct, KeyError ...)
        raise EnvstrataError(f"{path}: not a readable glTF file ({first_line(exc)})") from None
    if gltf is None:
        raise EnvstrataError(f"{path}: not a readable glTF file")
    defs = ((gltf.extensions or {}).get("KHR_lights_punctual") or {}).get("lights") or []
    nodes = gltf.nodes or []
    children = {c for n in nodes for c in (n.children or [])}
    if gltf.scenes:
        roots = gltf.scenes[gltf.scene or 0].nodes or []
    else:
        roots = [i for i in range(len(nodes)) if i not in children]
    directions, power, kappa = [], [], []
    stack = [(i, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))) for i in roots]
    seen = set()
    while stack:
        index, parent = stack.pop(0)
        if index in seen or not 0 <= index < len(nodes):
            raise EnvstrataError(f"{path}: node {index} is missing or in a cycle")
        seen.add(index)
        node = nodes[index]
        world = _matmul(parent, _node_linear(node))
        stack[:0] = [(c, world) for c in node.children or []]
        ref = (node.extensions or {}).get("KHR_lights_punctual")
        if ref is None:
            continue
        k = ref.get("light") if isinstance(ref, dict) else None
        if not isinstance(k, int) or not 0 <= k < len(defs):
            raise EnvstrataError(f"{path}: node {index} names light {k!r}, not one of the file's {len(defs)}")
        light = defs[k]
        if light.get("type") != "directional":
            raise EnvstrataError(f"{path}: light {k} is a {light.get('type')} light; only directional lights are read")
        d = [world[r][2] for r in range(3)]
        norm = math.sqrt(sum(c * c for c in d))
        if not norm > 0:
            raise EnvstrataError(f"{path}: node {index}'s transform has no direction (a zero scale?)")
        directions.append([c / norm for c in d])
        intensity = light.get("intensity", 1.0)
        colour = light.get("color", [1.0, 1.0, 1.0])
        if not isinstance(intensity, (int, float)) or not isinstance(colour, list) or len(colour) != 3:
            raise EnvstrataError(f"{path}: light {k}'s intensity or color is malformed")
        power.append([float(intensity) * float(c) for c in colour])
        extras = light.get("extras") if isinstance(light.get("extras"), dict) else {}
        if "sharpness" not in extras:
            kappa.append(None)
        else:  # null: a delta
            kappa.append(math.inf if extras["sharpness"] is None else extras["sharpness"])
    if not directions:
        raise EnvstrataError(f"{path}: holds no KHR_lights_punctual directional light in its scene")
    meta = (gltf.extras or {}).get("envstrata") if isinstance(gltf.extras, dict) else None
    lobes = kappa if all(k is not None for k in kappa) else None
    return LightSet.from_dict(
        payload(meta if isinstance(meta, dict) else {}, directions, power, lobes), source=str(path)
    )


def _node_linear(node) -> tuple:
    """The 3×3 linear part of a glTF node's transform (its ``matrix``, column-major, or R·S)."""
    if node.matrix:
        m = node.matrix
        return tuple(tuple(float(m[c * 4 + r]) for c in range(3)) for r in range(3))
    x, y, z, w = node.rotation or (0.0, 0.0, 0.0, 1.0)
    s = node.scale or (1.0, 1.0, 1.0)
    rot = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    return tuple(tuple(rot[r][c] * s[c] for c in range(3)) for r in range(3))


def _matmul(a, b) -> tuple:
    return tuple(tuple(sum(a[r][i] * b[i][c] for i in range(3)) for c in range(3)) for r in range(3))
