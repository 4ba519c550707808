"""The scenes a renderer draws: the registry (:mod:`renderers.scenes.base`) and one module per built-in scene."""

from .base import (
    MESH_SUFFIXES,
    Scene,
    SceneInfo,
    get_scene,
    load_mesh,
    register,
    registered_scenes,
    scene_help,
    scene_names,
)

__all__ = [
    "MESH_SUFFIXES",
    "Scene",
    "SceneInfo",
    "get_scene",
    "load_mesh",
    "register",
    "scene_help",
    "scene_names",
    "registered_scenes",
]
