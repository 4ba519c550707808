"""The layer rule of issue 16, checked on the source: which package may import which.

    pipeline.core ← pipeline.numerics ← pipeline.samplers
    pipeline.core ← renderers            pipeline.core ← pipeline.metrics
    all of those ← pipeline.experiments ← cli

Every module of ``pipeline``, ``renderers`` and ``cli`` is parsed with ``ast``; every import
counts, at any depth (lazy imports inside functions too), and so does
``importlib.import_module`` of a constant name. The package ``pipeline`` itself re-exports
core's API and is held to core's rule.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import REPO

PACKAGES = ("pipeline", "renderers", "cli")

#: The layers each layer may import (its own included).
ALLOWED = {
    "core": {"core"},
    "numerics": {"core", "numerics"},
    "samplers": {"core", "numerics", "samplers"},
    "renderers": {"core", "renderers"},
    "metrics": {"core", "metrics"},
    "experiments": {"core", "numerics", "samplers", "renderers", "metrics", "experiments"},
    "cli": {"core", "numerics", "samplers", "renderers", "metrics", "experiments", "cli"},
}


def layer(module: str) -> str | None:
    """The layer of a project module, or None for a module outside the project."""
    parts = module.split(".")
    if parts[0] in ("cli", "renderers"):
        return parts[0]
    if parts[0] != "pipeline":
        return None
    if len(parts) == 1:
        return "core"  # the package's facade
    if parts[1] in ("core", "numerics", "samplers", "metrics", "experiments"):
        return parts[1]
    if parts[1] == "lighting_error":
        return "metrics"  # the renderer-free metric, beside the image metrics
    return "unlayered"


def project_modules() -> dict[str, Path]:
    """Every module of the project's packages by dotted name."""
    modules = {}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def imported_modules(module: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``module`` (at ``path``) imports, at any depth of its code."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # ``from package import submodule`` imports the submodule
            subs = {f"{base}.{alias.name}" for alias in node.names if f"{base}.{alias.name}" in known}
            found.update(subs or {base})
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.add(node.args[0].value)
    return {name for name in found if layer(name) is not None}


def _imports() -> list[tuple[str, str]]:
    modules = project_modules()
    known = set(modules)
    return sorted(
        (module, target) for module, path in modules.items() for target in imported_modules(module, path, known)
    )


def test_every_module_has_a_layer():
    unlayered = [m for m in project_modules() if layer(m) == "unlayered"]
    assert not unlayered, f"modules outside the layers (put them in one): {unlayered}"


def test_the_layer_rule():
    broken = [(module, target) for module, target in _imports() if layer(target) not in ALLOWED[layer(module)]]
    assert not broken, "imports against the layer rule:\n" + "\n".join(f"  {m} -> {t}" for m, t in broken)


@pytest.mark.parametrize(
    "source, want",
    [
        ("import pipeline.samplers.tmms", {"pipeline.samplers.tmms"}),
        ("def f():\n    from cli import sweep\n", {"cli.sweep"}),
        ("from ..numerics.meanshift import x", {"pipeline.numerics.meanshift"}),
        ("from . import base", {"pipeline.samplers.base"}),
        ("import importlib\nimportlib.import_module('renderers.api')", {"renderers.api"}),
        ("import numpy, torch", set()),
    ],
)
def test_imports_are_found_at_any_depth(tmp_path, source, want):
    path = tmp_path / "lightcuts.py"
    path.write_text(source)
    known = {"cli.sweep", "pipeline.samplers.base", "pipeline.numerics.meanshift"}
    assert imported_modules("pipeline.samplers.lightcuts", path, known) == want
