"""Checks of the arguments of the public API: a wrong shape, dtype, device or value is one
clear :class:`EnvstrataError`, never a silently wrong result (an (H, W, 3) image passed to
:func:`pipeline.rotate` used to roll its colour channels) or a library's traceback."""

from __future__ import annotations

import math
import numbers

import torch

from .errors import EnvstrataError


def check_radiance(x, what: str, batch: bool = True, equirect: bool = True) -> None:
    """``x`` must be a floating-point tensor of shape (3, H, W), or (B, 3, H, W) with
    ``batch`` (any (..., 3, H, W) when ``batch`` is None), holding values (not on the meta
    device), with W = 2H when ``equirect`` (an equirectangular map)."""
    if not isinstance(x, torch.Tensor):
        raise EnvstrataError(f"{what}: expected a torch.Tensor of shape (3, H, W), got {type(x).__name__}")
    if not x.dtype.is_floating_point:  # bool, integers and complex numbers are no radiance
        raise EnvstrataError(f"{what}: expected a floating-point tensor, got dtype {x.dtype}")
    if x.device.type == "meta":
        raise EnvstrataError(f"{what}: the tensor is on the meta device, which holds no values")
    shape = tuple(x.shape)
    dims_ok = x.dim() >= 3 if batch is None else x.dim() in ((3, 4) if batch else (3,))
    if not dims_ok or shape[-3] != 3:
        layout = "(3, H, W) or (B, 3, H, W)" if batch else "(3, H, W)"
        hint = "; for an (H, W, 3) image pass x.permute(2, 0, 1)" if x.dim() >= 3 and shape[-1] == 3 else ""
        raise EnvstrataError(f"{what}: expected shape {layout}, colour channels first, got {shape}{hint}")
    if x.numel() == 0:
        raise EnvstrataError(f"{what}: the tensor is empty (shape {shape})")
    if equirect and shape[-1] != 2 * shape[-2]:
        raise EnvstrataError(f"{what}: an equirectangular map must be 2:1 (W = 2H), got {shape[-1]}x{shape[-2]}")


def check_angle(degrees, what: str) -> float:
    """``degrees`` as a finite float."""
    if isinstance(degrees, bool) or not isinstance(degrees, numbers.Real) or not math.isfinite(float(degrees)):
        raise EnvstrataError(f"{what}: the angle must be a finite number of degrees, got {degrees!r}")
    return float(degrees)


def check_size(height, width, what: str) -> None:
    """``height`` and ``width`` must be positive integers."""
    for name, value in (("height", height), ("width", width)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise EnvstrataError(f"{what}: {name} must be a positive integer, got {value!r}")
