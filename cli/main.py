"""``envstrata``: one entry point, one subcommand module each.

Each subcommand module exposes ``add_parser(subparsers)`` and ``run(args) -> int``; it is
imported only when its subcommand runs (or its help is asked for), so ``--version`` and ``--help``
load no torch or warp. Its one-line help and its example are here, in :data:`SUBCOMMANDS`.
Problems with the user's input surface as :class:`pipeline.core.errors.EnvstrataError`:
printed as one line ``envstrata: error: ...`` with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

#: Subcommand modules under ``cli/`` and their one-line help, in the order ``--help`` lists them.
SUBCOMMANDS = {
    "info": "print size, dynamic range, power, peak direction and tone-mapping parameters",
    "methods": "list the sampling methods with a description and their paper reference",
    "sample": "turn an environment map into N directional lights",
    "render": "ray-cast a scene lit by a lights file, or its ground truth",
    "sequence": "sample, render and score every frame of a sequence with every method",
    "sweep": "rotation, viewpoint, sample-count or material sweeps (paper Sec. 4)",
    "bench": "sampling time against rendering error for every method and N",
    "paper": "the paper's Section 4: every table and figure, and the claims' verdicts",
    "report": "write DIR/report.html (plots, tables, renderings) from DIR/metrics.csv",
    "score": "score a rendering (ours, Mitsuba's, ...) against a GT image or the exact GT of a scene",
    "sky": "a day of Mitsuba's Hosek-Wilkie sun and sky as EXR frames (needs envstrata[sky])",
}
#: Subcommands that run warp kernels: warp is initialised quietly before they start.
WARP_COMMANDS = ("sample", "render", "sequence", "sweep", "bench", "paper", "score")


def version() -> str:
    """The installed envstrata's version (pyproject.toml's, when run from a checkout)."""
    from importlib import metadata

    try:
        return metadata.version("envstrata")
    except metadata.PackageNotFoundError:
        import tomllib
        from pathlib import Path

        with open(Path(__file__).resolve().parent.parent / "pyproject.toml", "rb") as fh:
            return tomllib.load(fh)["project"]["version"]


#: One example per subcommand, shown at the end of its --help.
EXAMPLES = {
    "info": "envstrata info grace --preview grace.png",
    "methods": "envstrata methods",
    "sample": "envstrata sample grace -n 300 --method median_cut --out lights.json --strata strata.png",
    "render": "envstrata render --scene girl --lights lights.json --envmap grace --out girl.exr --png",
    "sequence": "envstrata sequence frames/ --scene girl -n 300 --out results/",
    "sweep": "envstrata sweep rotation grace --out rot/",
    "bench": "envstrata bench synthetic:sky:128 -n 80,160 --methods tmms,median_cut --out bench/",
    "paper": "envstrata paper --out paper/ --quick",
    "report": "envstrata report results/",
    "score": "envstrata score mitsuba.exr --scene ball --envmap grace --no-ambient",
    "sky": "envstrata sky sunsky:48.14,11.58,2026-06-21,10:tz=2 --out munich/ --height 256",
}


class _Listed:
    """The subparsers action as a subcommand module sees it: each command gets its help from SUBCOMMANDS."""

    def __init__(self, action):
        self.action = action

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        kwargs.setdefault("help", SUBCOMMANDS[name])
        return self.action.add_parser(name, **kwargs)


def _add_verbosity(parser, default) -> None:
    """-v/-q, on the top-level parser (``default`` False) and, not overriding it, after every
    subcommand (``default`` SUPPRESS: an option not given there leaves the top-level value)."""
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument("-v", "--verbose", action="store_true", default=default, help="print debug messages too")
    loud.add_argument(
        "-q", "--quiet", action="store_true", default=default, help="print only warnings and errors, no progress bars"
    )


def build_parser(full=None) -> argparse.ArgumentParser:
    """The parser; the subcommands in ``full`` (default: all) with their options, their modules
    imported; the others listed by name and help only."""
    parser = argparse.ArgumentParser(
        prog="envstrata",
        description="Environment maps to directional lights (tone-mapped mean-shift sampling and its baselines).",
    )
    _add_verbosity(parser, False)
    parser.add_argument("--version", action="version", version=f"envstrata {version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    listed = _Listed(subparsers)
    for name in SUBCOMMANDS:
        if full is None or name in full:
            importlib.import_module(f"cli.{name}").add_parser(listed)
        else:
            listed.add_parser(name)
        sub = subparsers.choices[name]
        _add_verbosity(sub, argparse.SUPPRESS)
        sub.epilog = f"example:\n  {EXAMPLES[name]}"
        sub.formatter_class = argparse.RawDescriptionHelpFormatter  # keeps the example's line as it is
    return parser


def _command(argv: list[str]) -> str | None:
    """The subcommand named in ``argv``: its first word that is not an option (the top-level
    options take no value)."""
    return next((word for word in argv if not word.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(full=[_command(argv)]).parse_args(argv)
    if os.environ.get("ENVSTRATA_TINY") == "1":  # the README's examples under test: every size capped
        from .tiny import apply_tiny

        apply_tiny(args)
    from pipeline.core.errors import EnvstrataError  # after parsing: --version and --help load no torch

    if args.verbose and args.quiet:
        print("envstrata: error: -v and -q contradict each other", file=sys.stderr)
        return 2
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="envstrata: %(message)s", stream=sys.stderr)
    if args.quiet and hasattr(args, "no_progress"):
        args.no_progress = True
    if args.command in WARP_COMMANDS:
        from pipeline.core.quiet import quiet_libraries

        quiet_libraries()
    try:
        return int(args.func(args) or 0)
    except EnvstrataError as exc:
        print(f"envstrata: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("envstrata: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
