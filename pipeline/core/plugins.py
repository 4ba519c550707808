"""Discovery of the modules that register themselves (samplers, scenes): the public modules of a package's
folders and the modules named by an entry-point group of the installed distributions.

A package's registry calls :func:`load_modules` before it answers: every public module (name not starting
with ``_``) of every folder of the package's ``__path__`` is imported, so a new module file needs no list
to be added to; so is every module an entry point of ``group`` names (a plug-in distribution declares it
in its pyproject.toml: ``[project.entry-points."envstrata.samplers"]`` ``mine = "my_pkg.my_sampler"``).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from importlib.metadata import entry_points

from .errors import EnvstrataError

#: The package folders last scanned, per package; the entry-point groups already read (once per process:
#: reading them costs milliseconds, and a registry is asked on every sampling).
_SCANNED: dict[str, tuple[str, ...]] = {}
_GROUPS_LOADED: set[str] = set()


def load_modules(package: str, group: str, skip: tuple[str, ...] = ("base",)) -> None:
    """Import the public modules of ``package`` (but ``skip``) and those the entry points of ``group`` name.

    Args:
        package: the dotted name of an imported package, e.g. ``"pipeline.samplers"``.
        group: the entry-point group of its plug-ins, e.g. ``"envstrata.samplers"``.
        skip: module names of the package that register nothing (its registry itself).
    """
    folders = tuple(sys.modules[package].__path__)
    if _SCANNED.get(package) != folders:
        for module in pkgutil.iter_modules(folders):
            if not module.name.startswith("_") and module.name not in skip:
                importlib.import_module(f"{package}.{module.name}")
        _SCANNED[package] = folders
    if group not in _GROUPS_LOADED:
        _GROUPS_LOADED.add(group)
        for entry in entry_points(group=group):
            try:
                entry.load()
            except ImportError as exc:
                raise EnvstrataError(
                    f"plug-in {entry.name} of {group} ({entry.value}): cannot import it ({exc})"
                ) from None
