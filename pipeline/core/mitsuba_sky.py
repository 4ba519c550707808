"""Mitsuba 3's ``sunsky`` emitter in this project's frame: the only module that imports Mitsuba, and
only inside the functions that need it (an optional dependency, ``pip install 'envstrata[sky]'``)."""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
import sys
import threading

import numpy as np

from .errors import EnvstrataError

#: The one line a sunsky source gives where Mitsuba is not installed.
MITSUBA_MISSING = "sunsky: needs Mitsuba 3 (pip install 'envstrata[sky]')"
#: Mitsuba's default solar aperture (degrees): the sun's mean angular diameter.
SUN_APERTURE_DEG = 0.5358

VARIANT_ENV = "ENVSTRATA_SUNSKY_VARIANT"
VARIANTS = ("llvm_ad_rgb", "scalar_rgb")


def require_mitsuba() -> None:
    """Raise the one-line error unless Mitsuba 3 can be imported (checked without importing it)."""
    try:
        found = importlib.util.find_spec("mitsuba") is not None
    except (ImportError, ValueError):  # a broken or blocked install (sys.modules["mitsuba"] = None)
        found = False
    if not found:
        raise EnvstrataError(MITSUBA_MISSING)


def _import_mitsuba():
    require_mitsuba()
    try:
        import drjit
        import mitsuba
    except ImportError as exc:
        raise EnvstrataError(f"{MITSUBA_MISSING}: {exc}") from None
    return mitsuba, drjit


_PROBE = """
import mitsuba as mi, drjit as dr
mi.set_variant("llvm_ad_rgb")
e = mi.load_dict({"type": "sunsky", "sun_direction": [0.0, 0.6, 0.8]})
si = dr.zeros(mi.SurfaceInteraction3f, 2)
si.wi = -mi.Vector3f([0.0, 0.0], [0.6, 0.0], [0.8, 1.0])
print(dr.sum(e.eval(si)[0]))
"""


@functools.lru_cache(maxsize=1)
def variant() -> str:
    """The Mitsuba variant frames are computed with: ``ENVSTRATA_SUNSKY_VARIANT`` if set, else
    ``llvm_ad_rgb`` when Dr.Jit's LLVM backend can compile the sunsky kernels, else ``scalar_rgb``.

    LLVM 15 aborts the whole process on one of the kernels, so: LLVM ≤ 15 (or none) →
    scalar; LLVM ≥ 19 → llvm; 16–18 → a one-off probe in a child process decides."""
    mi, dr = _import_mitsuba()
    chosen = os.environ.get(VARIANT_ENV, "").strip()
    if chosen:
        if chosen not in VARIANTS or chosen not in mi.variants():
            available = [v for v in VARIANTS if v in mi.variants()]
            raise EnvstrataError(f"{VARIANT_ENV}={chosen}: not a usable variant here (use one of {available})")
        return chosen
    if "llvm_ad_rgb" not in mi.variants():
        return "scalar_rgb"
    try:
        major = int(dr.detail.llvm_version()[0])
    except Exception:  # no LLVM at all, or an old Dr.Jit without the query
        return "scalar_rgb"
    if major >= 19:
        return "llvm_ad_rgb"
    if major < 16:
        return "scalar_rgb"
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return "scalar_rgb"
    return "llvm_ad_rgb" if probe.returncode == 0 else "scalar_rgb"


class _Variant:
    """Mitsuba switched to ``name`` for the duration, and back to what it was."""

    def __init__(self, mi, name: str):
        self.mi, self.name = mi, name

    def __enter__(self):
        self.old = self.mi.variant()
        if self.old != self.name:
            self.mi.set_variant(self.name)
        return self.mi

    def __exit__(self, *exc):
        if self.old is not None and self.old != self.name:
            self.mi.set_variant(self.old)


#: Our frame (+Y up) from Mitsuba's sunsky frame (+Z up): x → x, y → −z, z → y.
TO_WORLD = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, -1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


class Evaluator:
    """Mitsuba's sunsky for one turbidity and albedo, as two emitters (sky alone, sun alone)
    whose sun direction is updated per frame. In the LLVM variant the direction is an opaque
    variable, so every frame reuses one compiled kernel."""

    def __init__(self, turbidity: float, albedo: float, variant_name: str | None = None):
        self.mi, self.dr = _import_mitsuba()
        self.variant = variant_name or variant()
        self.turbidity, self.albedo = float(turbidity), float(albedo)
        self.lock = threading.Lock()
        with _Variant(self.mi, self.variant) as mi:
            base = {
                "type": "sunsky",
                "sun_direction": [0.0, 1.0, 0.0],
                "turbidity": self.turbidity,
                "albedo": self.albedo,
                "sun_aperture": SUN_APERTURE_DEG,
                "to_world": mi.ScalarTransform4f([list(row) for row in TO_WORLD]),
            }
            self.sky_emitter = mi.load_dict({**base, "sun_scale": 0.0})
            self.sun_emitter = mi.load_dict({**base, "sky_scale": 0.0})
            self.params = [mi.traverse(e) for e in (self.sky_emitter, self.sun_emitter)]
        self.sun = None

    @property
    def model(self) -> str:
        import mitsuba

        return (
            f"Mitsuba {mitsuba.__version__} sunsky (Hosek-Wilkie 2012/2013 sky and sun), {self.variant}, "
            f"turbidity {self.turbidity:g}, albedo {self.albedo:g}, sun aperture {SUN_APERTURE_DEG:g} deg"
        )

    def set_sun(self, direction) -> None:
        direction = tuple(float(v) for v in np.asarray(direction, dtype=np.float64))
        if direction == self.sun:
            return
        mi, dr = self.mi, self.dr
        for params in self.params:
            value = mi.Vector3f(*direction)
            if self.variant.startswith("llvm"):
                dr.make_opaque(value)
            params["sun_direction"] = value
            params.update()
        self.sun = direction

    def emitted(self, which: str, directions: np.ndarray) -> np.ndarray:
        """Radiance (N, 3) float64 of the sky or the sun alone towards ``directions`` (N, 3) of our frame."""
        emitter = self.sky_emitter if which == "sky" else self.sun_emitter
        d = np.ascontiguousarray(directions, dtype=np.float32)
        mi, dr = self.mi, self.dr
        if not len(d):
            return np.zeros((0, 3))
        if self.variant.startswith("scalar"):
            si = dr.zeros(mi.SurfaceInteraction3f)
            out = np.empty((len(d), 3))
            for k, (x, y, z) in enumerate(d.tolist()):
                si.wi = mi.Vector3f(-x, -y, -z)
                value = emitter.eval(si)
                out[k] = (value[0], value[1], value[2])
            return out
        # Dr.Jit compiles a kernel per array size: pad to a power of two (at least 1024), so
        # that a day's frames share a handful of kernels, cached on disk after the first run.
        size = max(1024, 1 << (len(d) - 1).bit_length())
        padded = np.zeros((size, 3), dtype=np.float32)
        padded[:, 1] = 1.0
        padded[: len(d)] = d
        si = dr.zeros(mi.SurfaceInteraction3f, size)
        si.wi = mi.Vector3f(-padded[:, 0], -padded[:, 1], -padded[:, 2])
        return np.array(emitter.eval(si), dtype=np.float64).T.reshape(size, 3)[: len(d)]

    def radiance(self, which: str, directions: np.ndarray, sun) -> np.ndarray:
        with self.lock, _Variant(self.mi, self.variant):
            self.set_sun(sun)
            return self.emitted(which, directions)


@functools.lru_cache(maxsize=4)
def evaluator(turbidity: float, albedo: float) -> Evaluator:
    """The cached :class:`Evaluator` of this process for a turbidity and albedo."""
    return Evaluator(turbidity, albedo)
