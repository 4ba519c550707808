"""Real data sets listed in ``data_manifest.yaml``, found under ``ENVSTRATA_DATA``.

>>> path = resolve("grace")   # doctest: +SKIP
>>> path.name
'grace.hdr'
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import yaml

from .errors import DataError

#: The manifest beside this module: in the repository a link to the top-level ``data_manifest.yaml``,
#: in a wheel the copy that the package data carries (``pyproject.toml``).
MANIFEST = Path(__file__).resolve().with_name("data_manifest.yaml")
ENV_VAR = "ENVSTRATA_DATA"


@dataclass(frozen=True)
class DataEntry:
    name: str
    file: str
    resolution: tuple[int, int]
    sha256: str
    licence: str
    source: str
    kind: str = ""


@lru_cache(maxsize=1)
def manifest() -> dict[str, DataEntry]:
    """Every entry of ``data_manifest.yaml`` by name (parsed with ``yaml.safe_load``)."""
    with open(MANIFEST, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    entries = {}
    for item in data.get("maps", []):
        entry = DataEntry(
            name=item["name"],
            file=item["file"],
            resolution=tuple(item["resolution"]),
            sha256=item["sha256"],
            licence=item["licence"],
            source=item["source"],
            kind=item.get("kind", ""),
        )
        entries[entry.name] = entry
    return entries


def data_root() -> Path | None:
    """The folder named by ``ENVSTRATA_DATA``, or None when it is unset."""
    value = os.environ.get(ENV_VAR)
    return Path(value) if value else None


def names(resolution: tuple[int, int] | None = None) -> list[str]:
    """Names of the manifest's maps, optionally only those of one (W, H) resolution."""
    return [e.name for e in manifest().values() if resolution is None or e.resolution == tuple(resolution)]


@lru_cache(maxsize=None)
def _sha256(path: Path, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def resolve(name: str, verify: bool = True) -> Path:
    """Path of the manifest entry ``name`` under ``ENVSTRATA_DATA``, checksum verified."""
    entries = manifest()
    if name not in entries:
        raise DataError(f"{name!r} is not in data_manifest.yaml; known: {', '.join(entries)}")
    entry = entries[name]
    root = data_root()
    if root is None:
        raise DataError(f"{name}: set {ENV_VAR} to the folder holding {entry.file} (download it from {entry.source})")
    path = root / entry.file
    if not path.is_file():
        raise DataError(f"{name}: {path} is missing; download it from {entry.source} ({entry.licence})")
    if verify:
        stat = path.stat()
        actual = _sha256(path, stat.st_size, stat.st_mtime_ns)
        if actual != entry.sha256:
            raise DataError(f"{name}: {path} has sha256 {actual[:12]}…, the manifest expects {entry.sha256[:12]}…")
    return path
