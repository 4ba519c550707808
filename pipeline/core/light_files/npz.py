"""The ``.npz`` lights file: the JSON lights file's fields as arrays (labels as an array)."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import torch

from ..errors import EnvstrataError, first_line
from ..lights import SCHEMA, SCHEMA_VERSION, LightSet


def write_npz(lights: LightSet, path: str | os.PathLike) -> None:
    """Write a LightSet as .npz (arrays + JSON strings for params/timing), atomically."""
    import numpy as np

    from ..atomic import atomic_path

    arrays = {
        "schema": np.array(SCHEMA),
        "version": np.array(SCHEMA_VERSION, np.int64),
        "directions": lights.directions.cpu().numpy(),
        "power": lights.power.cpu().numpy(),
        "method": np.array(lights.method),
        "size": np.array([lights.width, lights.height], np.int64),
        "params": np.array(json.dumps(lights.params)),
        "timing_s": np.array(json.dumps(lights.timing_s)),
        "map": np.array(json.dumps(lights.source)),
    }
    if lights.labels is not None:
        arrays["labels"] = lights.labels.cpu().numpy()
    if lights.sharpness is not None:
        arrays["sharpness"] = lights.sharpness.cpu().numpy()  # inf: a delta light
    if lights.power_dropped is not None:
        arrays["power_dropped"] = lights.power_dropped.cpu().numpy()
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def read_npz(path: str | os.PathLike) -> LightSet:
    """Read a LightSet written by :func:`write_npz` (no pickles are ever loaded)."""
    import numpy as np

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("directions", "power") if k not in data]
            if missing:
                raise EnvstrataError(f"{path}: missing array(s) {', '.join(missing)}")
            size = data["size"].tolist() if "size" in data else [0, 0]
            payload = {
                "method": str(data["method"]) if "method" in data else "",
                "directions": data["directions"].tolist(),
                "power": data["power"].tolist(),
                "params": json.loads(str(data["params"])) if "params" in data else {},
                "timing_s": json.loads(str(data["timing_s"])) if "timing_s" in data else {},
                "map": json.loads(str(data["map"])) if "map" in data else {},
                "width": size[0] if len(size) == 2 else None,
                "height": size[1] if len(size) == 2 else None,
                "power_dropped": data["power_dropped"].tolist() if "power_dropped" in data else None,
            }
            if "schema" in data:
                payload.update(schema=str(data["schema"]), version=data["version"].tolist())
            labels = data["labels"] if "labels" in data else None
            sharpness = data["sharpness"].astype("float64") if "sharpness" in data else None
    except FileNotFoundError:
        raise EnvstrataError(f"{path}: no such lights file") from None
    except (OSError, ValueError, KeyError, RecursionError, zipfile.BadZipFile) as exc:
        raise EnvstrataError(f"{path}: not a readable lights .npz ({first_line(exc)})") from None
    lights = LightSet.from_dict(payload, source=str(path))
    if labels is not None:
        # Checked before the cast to int32, which would wrap an int64 index into range.
        if (
            not np.issubdtype(labels.dtype, np.integer)
            or tuple(labels.shape) != (lights.height, lights.width)
            or labels.min() < 0
            or labels.max() >= len(lights)
        ):
            raise EnvstrataError(f"{path}: 'labels' is not a {lights.width}x{lights.height} map of light indices")
        lights.labels = torch.from_numpy(labels.astype("int32"))
    if sharpness is not None:
        if sharpness.shape != (len(lights),) or np.isnan(sharpness).any() or (sharpness < 0).any():
            raise EnvstrataError(f"{path}: 'sharpness' must hold one lobe sharpness >= 0 (inf: a delta) per light")
        lights.sharpness = torch.from_numpy(sharpness)
    return lights
