"""Is a run's ground truth good enough to rank the methods? Its resolution and its own error, recorded.

A ground truth downsampled to fewer lights than the map has pixels is itself an
approximation; when its error is of the order of the methods' errors, rankings built on
it are compressed and partly random. After a ``sequence``/``sweep``/``bench`` run,
:func:`record` estimates the ground truth's error on a few frames as the relative RMSE
(:func:`pipeline.metrics.relative_rmse`, over the scene's pixels) between the ground
truth and the same ground truth at half its resolution — the error of a resolution
step, an estimate on the high side of the ground truth's own — and writes
``gt_adequacy.json`` in the result folder. It warns, in the log and (through that file) in the report,
when the ground truth is coarser than the map *and* that error is more than
:data:`RATIO` of the best method's mean relative RMSE.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from pathlib import Path
from typing import Sequence

import torch

from pipeline.core.atomic import write_text_atomic
from pipeline.core.envmap import downsample, downsample_factor
from pipeline.core.errors import EnvstrataError, first_line
from pipeline.metrics import relative_rmse

from .result_folder import ResultFolder

log = logging.getLogger("envstrata")

#: Frames the estimate looks at (evenly spread over the run).
SAMPLE_FRAMES = 3
#: Warn when the GT's estimated error exceeds this fraction of the best method's error.
RATIO = 0.2


def check_resolution(resolution, map_shape, name: str) -> None:
    """Refuse, before any work, a ``WxH`` ground-truth ``resolution`` that the map ``name`` of
    ``map_shape`` (..., H, W) cannot be downsampled to: finer than the map, or not the map divided
    by one integer factor (every frame of the run would fail on it)."""
    if resolution == "full":
        return
    h, w = int(map_shape[-2]), int(map_shape[-1])
    target_w, target_h = (int(v) for v in resolution)
    if target_w > w or target_h > h:
        raise EnvstrataError(
            f"--gt-resolution {target_w}x{target_h} is finer than the {w}x{h} map {name}: a ground truth has at "
            "most one light per map pixel; use full or the map divided by an integer factor"
        )
    downsample_factor(w, h, (target_w, target_h), f"{name}: --gt-resolution")


def half_resolution(resolution, map_shape) -> "tuple[int, int] | str | None":
    """The GT half as fine as ``resolution`` on a map of ``map_shape`` (..., H, W), or None when
    there is none (a 2:1 size with an odd side). For ``"full"``: half the map's own size."""
    w, h = (map_shape[-1], map_shape[-2]) if resolution == "full" else (int(resolution[0]), int(resolution[1]))
    if w % 2 or h % 2 or h < 2:
        return None
    return (w // 2, h // 2)


def gt_error(scene, radiance: torch.Tensor, resolution, **kwargs) -> float | None:
    """Relative RMSE between the GT at ``resolution`` and at half of it, over the scene's pixels.

    ``kwargs`` go to :func:`renderers.ground_truth` (image size, view, material, device,
    cache). The half of a full GT is the exact GT of the map downsampled by 2 (the same
    lights as a (W/2, H/2) ground truth, rendered by the exact engine).
    """
    import renderers

    half = half_resolution(resolution, radiance.shape)
    if half is None:
        return None
    from renderers.ground_truth import default_cache_dir

    gt, mask = renderers.ground_truth(scene, radiance, resolution=resolution, **kwargs)
    # The coarser GTs are cached in a folder of their own: the run's GT cache keeps one entry per unit.
    base = kwargs.get("cache_dir")
    coarse_kw = dict(kwargs, cache_dir=(Path(base) if base is not None else default_cache_dir()) / "half")
    if resolution == "full":
        coarse, _ = renderers.ground_truth(scene, downsample(radiance, 2), resolution="full", **coarse_kw)
    else:
        coarse, _ = renderers.ground_truth(scene, radiance, resolution=half, **coarse_kw)
    if not mask.any():
        return None
    return float(relative_rmse(coarse.permute(2, 0, 1)[None], gt.permute(2, 0, 1), mask)[0])


def best_method_error(folder: ResultFolder) -> tuple[str, float] | None:
    """(method, mean relative RMSE) of the method with the lowest mean relative RMSE in ``folder``."""
    if not folder.metrics_csv.is_file():
        return None
    sums: dict[str, list[float]] = {}
    for row in folder.read_metrics():
        try:
            value = float(row["rel_rmse"])
        except (KeyError, TypeError, ValueError):
            continue
        if math.isfinite(value):
            sums.setdefault(row["method"], []).append(value)
    if not sums:
        return None
    method = min(sums, key=lambda m: sum(sums[m]) / len(sums[m]))
    return method, sum(sums[method]) / len(sums[method])


def record(out: Path, settings, frames: Sequence, device, cache_dir, progress: bool = False) -> dict:
    """Estimate the run's GT error on a few ``frames``, compare it with the best method, write
    ``gt_adequacy.json`` in the result folder ``out`` and warn when the GT is too coarse. Returns what
    it wrote. ``progress``: a bar over the frames (and the first exact GT at half resolution's own)."""
    from .progress import gt_progress, phase_bar

    folder = ResultFolder(out)
    chosen = list(frames)
    if len(chosen) > SAMPLE_FRAMES:
        step = (len(chosen) - 1) / (SAMPLE_FRAMES - 1)
        chosen = [chosen[round(k * step)] for k in range(SAMPLE_FRAMES)]
    errors, map_size = {}, None
    bar = phase_bar(len(chosen), "GT at half resolution", enabled=progress, unit="frame")
    for frame in chosen:
        bar.update(1)
        try:
            with _said_before():
                radiance = frame.load()
        except Exception as exc:  # noqa: BLE001 — a frame that failed in the run is logged there
            log.debug("GT adequacy: frame %s not loaded: %s", frame.name, exc)
            continue
        map_size = [int(radiance.shape[-1]), int(radiance.shape[-2])]
        look = {key: frame.setting(settings, key) for key in ("view", "material", "ks", "ns")}
        look["progress"] = gt_progress("exact GT (half resolution), first of the view", enabled=progress)
        error = gt_error(
            settings.scene,
            radiance.to(device),
            settings.gt_resolution,
            width=settings.width,
            height=settings.height,
            device=device,
            cache_dir=cache_dir,
            **look,
        )
        if error is not None:
            errors[frame.name] = error
    bar.close()
    resolution = settings.gt_resolution
    coarser = map_size is not None and resolution != "full" and int(resolution[0]) < map_size[0]
    best = best_method_error(folder)
    estimate = max(errors.values()) if errors else None
    warn = bool(coarser and estimate is not None and best is not None and estimate > RATIO * best[1])
    data = {
        "gt_resolution": resolution if isinstance(resolution, str) else list(resolution),
        "map": map_size,
        "coarser_than_map": bool(coarser),
        "gt_error": estimate,
        "gt_error_per_frame": errors,
        "best_method": best[0] if best else None,
        "best_rel_rmse": best[1] if best else None,
        "ratio": RATIO,
        "warning": None,
    }
    if warn:
        data["warning"] = (
            f"the ground truth ({_label(resolution)} lights for a {map_size[0]}x{map_size[1]} map) "
            f"is itself about {estimate:.3g} off (relative RMSE against half its resolution), more "
            f"than {RATIO:g} of the best method's error ({best[0]}: {best[1]:.3g}): rankings may be "
            f"compressed or random; rerun with --gt-resolution full"
        )
        log.warning("%s: %s", folder.root, data["warning"])
    write_text_atomic(folder.gt_adequacy_json, json.dumps(data, indent=1) + "\n")
    return data


@contextlib.contextmanager
def _said_before():
    """The run loaded these frames and warned about them (``--sanitize``'s count) already: loading
    them again here says nothing twice."""
    logger = logging.getLogger("envstrata")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _label(resolution) -> str:
    return resolution if isinstance(resolution, str) else f"{int(resolution[0])}x{int(resolution[1])}"


def read(folder: Path) -> dict | None:
    """The result folder's ``gt_adequacy.json``, or None when there is none; one EnvstrataError naming
    the file when it is no JSON or not of the shape :func:`record` writes."""
    path = ResultFolder(folder).gt_adequacy_json
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, ValueError) as exc:
        raise EnvstrataError(f"{path}: not valid JSON ({first_line(exc)}); {_RERUN}") from None
    if (problem := shape_problem(data)) is not None:
        raise EnvstrataError(f"{path}: {problem}; {_RERUN}")
    return data


_RERUN = "delete it or rerun the command that wrote the folder (it is rewritten at the end of every run)"


def shape_problem(data) -> str | None:
    """None when ``data`` is of the shape :func:`record` writes (what :func:`html_note` reads), else what is wrong."""
    if not isinstance(data, dict):
        return f"expected a JSON object, got {type(data).__name__}"
    resolution = data.get("gt_resolution")
    if not (resolution == "full" or _ints(resolution, 2)):
        return f"gt_resolution must be 'full' or [W, H], got {resolution!r}"
    if data.get("map") is not None and not _ints(data["map"], 2):
        return f"map must be [W, H] or null, got {data['map']!r}"
    for key in ("gt_error", "best_rel_rmse"):
        value = data.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            return f"{key} must be a number or null, got {value!r}"
    for key in ("best_method", "warning"):
        if data.get(key) is not None and not isinstance(data[key], str):
            return f"{key} must be text or null, got {data[key]!r}"
    return None


def _ints(value, count: int) -> bool:
    return (
        isinstance(value, list)
        and len(value) == count
        and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    )


def note_text(data: dict) -> str:
    """The ground truth in one sentence: "exact: every map pixel a light" for a full GT, else its
    lights; then its resolution sensitivity (the relative RMSE against the GT at half its
    resolution — a measure of how much a coarser GT would change, not the exact GT's error)
    beside the best method's mean relative RMSE."""
    res = _label(data.get("gt_resolution") or "?")
    error = data.get("gt_error")
    best = data.get("best_rel_rmse")
    size = f"{data['map'][0]}x{data['map'][1]}" if data.get("map") else ""
    if res == "full" or (size and res == size):  # a WxH of the map's own size is every pixel too
        text = "Ground truth: exact: every map pixel a light" + (f" ({size} map)" if size else "")
    else:
        text = f"Ground truth: {res} lights" + (f" for a {size} map" if size else "") + ", not exact"
    if error is not None:
        text += f"; resolution sensitivity (relative RMSE against the GT at half its resolution): {error:.3g}"
    if best is not None:
        text += f"; best method {data.get('best_method')}: relative RMSE {best:.3g}"
    return text + "."


def html_note(data: dict) -> str:
    """The report's paragraph on the ground truth (:func:`note_text`), and the warning when a GT
    coarser than the map is too coarse for the methods it scores."""
    import html

    text = html.escape(note_text(data))
    if data.get("warning"):
        return (
            f'<p class="warning" style="color:#a00;font-weight:bold">Warning: {html.escape(data["warning"])}.</p>'
            f'<p class="gt">{text}</p>'
        )
    return f'<p class="gt">{text}</p>'
