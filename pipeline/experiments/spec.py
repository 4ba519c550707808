"""What a run computes: its settings, its frames, and the methods it compares by default.

A *run* is one resumable job of ``envstrata sequence``, ``sweep``, ``bench`` or one experiment
of ``envstrata paper``: every frame (or sweep cell) sampled with every method, rendered and
scored against its ground truth (:mod:`pipeline.experiments.runner`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Callable

import torch

from pipeline.samplers import methods as registered_methods


def compared_methods(temporal: bool = False) -> tuple[str, ...]:
    """The methods a run compares by default: the registry's samplers in its listing order (the row
    order of ``metrics.csv``), the reference (``SamplerInfo.is_reference``, the ground truth) left out.

    Args:
        temporal: also the temporally coherent variants (a time sequence's default; in a sweep or
            bench the frames are no sequence, and tmms_temporal would only repeat tmms).
    """
    return tuple(
        name for name, info in registered_methods().items() if not info.is_reference and (temporal or not info.temporal)
    )


@dataclass
class RunSettings:
    """What a run computes; stored in ``run.json`` so a resume cannot mix runs."""

    scene: str = "girl"
    n: int = 300
    methods: list[str] = field(default_factory=lambda: list(compared_methods()))
    width: int = 128
    height: int = 128
    gt_resolution: "tuple[int, int] | str" = (128, 64)  # or "full": every pixel of the map a light
    material: str = "diffuse"
    ks: float | None = None
    ns: float | None = None
    #: "delta" or "lobe": how the renderer shades the lights (renderers.render's light_model).
    light_model: str = "delta"
    view: int = 0
    seed: int = 0
    jod: bool = True
    save_images: bool = False
    #: Runs (seeds seed, seed+1, ...) averaged for randomised methods (the paper averages 10).
    runs: int = 1
    #: Column the report plots metrics against ("" = frame order).
    x_column: str = ""
    #: Extra parameters per method, e.g. {"tmms": {"cache": False}} to time every stage (``--param``).
    sampler_params: dict = field(default_factory=dict)
    #: Frames are a time sequence: record the ``flicker`` of each frame against the previous
    #: one, and reuse the results of a frame that repeats the previous one (sweeps: False).
    temporal: bool = True
    #: A frame whose max |difference| to the previous frame is at most this fraction of the
    #: previous frame's max radiance counts as unchanged (0: bit-identical only).
    unchanged_tolerance: float = 0.0
    #: Also score every method's lights with the renderer-free, exact
    #: :func:`pipeline.metrics.lighting_error` (columns ``lighting_diffuse``, ``lighting_cos20``).
    lighting_error: bool = False
    #: Sample for the scene rendered (``--scene-aware``): directions its visible points cannot
    #: receive are left out (:mod:`pipeline.experiments.scene_aware`); rows gain ``power_dropped``.
    scene_aware: bool = False

    def to_json(self) -> dict:
        data = asdict(self)
        if not self.scene_aware:  # run.json of scene-blind runs as before, so they still resume
            del data["scene_aware"]
        data["gt_resolution"] = self.gt_resolution if isinstance(self.gt_resolution, str) else list(self.gt_resolution)
        # As run.json reads back (a tuple-valued parameter as a list), so a resume compares equal.
        data["sampler_params"] = json.loads(json.dumps(self.sampler_params))
        return data


def merge_sampler_params(base: dict, extra: dict) -> dict:
    """Per method, the parameters of ``extra`` over those of ``base`` (both ``{method: {key: value}}``)."""
    return {m: {**base.get(m, {}), **extra.get(m, {})} for m in {**base, **extra}}


@dataclass
class Frame:
    """A frame or sweep cell: a name, a map loader (skipped frames are never read), and for sweeps
    ``overrides`` of the settings (``n``, ``view``, ``material``, ``ks``, ``ns``) and extra
    ``columns`` recorded in its rows (e.g. the rotation angle)."""

    name: str
    load: Callable[[], torch.Tensor]
    overrides: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)

    def setting(self, settings: RunSettings, key: str):
        return self.overrides.get(key, getattr(settings, key))

    def detached(self) -> "Frame":
        """This frame without its loader: what travels to a worker beside the loaded map."""
        return Frame(self.name, _not_loadable, dict(self.overrides), dict(self.columns))


def _not_loadable():
    raise RuntimeError("a detached frame travels with its radiance; it is never loaded again")


def unit_label(frames: list[Frame]) -> str:
    """A unit's name in progress and timing output: its first frame (+ how many more)."""
    return frames[0].name + (f"+{len(frames) - 1}" if len(frames) > 1 else "")
