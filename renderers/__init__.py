"""The warp-lang ray caster that judges samplers: scenes, materials, shadows, ground truth.

>>> import renderers                                                     # doctest: +SKIP
>>> image, mask = renderers.render("girl", lights, material="phong", ks=0.6, ns=10)
>>> gt, mask = renderers.ground_truth("girl", envmap, resolution=(256, 128))

This package never imports a sampler: lights come in as :class:`pipeline.core.lights.LightSet`.
"""

from .api import render, resolve_ambient
from .camera import Camera, orbit_views
from .ground_truth import convergence_report, ground_truth, ground_truth_lights
from .materials import Material, ambient_of_map, material, table1
from .raycaster import Skips
from .scenes import Scene, get_scene, load_mesh, scene_help, scene_names

__all__ = [
    "render",
    "ground_truth",
    "ground_truth_lights",
    "convergence_report",
    "orbit_views",
    "get_scene",
    "load_mesh",
    "Scene",
    "scene_names",
    "scene_help",
    "Camera",
    "Material",
    "material",
    "table1",
    "ambient_of_map",
    "resolve_ambient",
    "Skips",
]
