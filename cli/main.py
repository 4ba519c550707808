"""``envstrata``: one entry point, one subcommand module each.

Each subcommand module exposes ``add_parser(subparsers)`` and ``run(args) -> int``.
Problems with the user's input surface as :class:`pipeline.core.errors.EnvstrataError`:
printed as one line ``envstrata: error: ...`` with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pipeline.core.errors import EnvstrataError

#: Subcommand modules under ``cli/``, in the order ``--help`` lists them.
SUBCOMMANDS = ("info", "methods", "sample", "render", "sequence", "sweep", "bench", "paper", "report")
#: Subcommands that run warp kernels: warp is initialised quietly before they start.
WARP_COMMANDS = ("sample", "render", "sequence", "sweep", "bench", "paper")


def version() -> str:
    """The installed envstrata's version (pyproject.toml's, when run from a checkout)."""
    from importlib import metadata

    try:
        return metadata.version("envstrata")
    except metadata.PackageNotFoundError:
        from pathlib import Path

        import tomllib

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
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="envstrata",
        description="Environment maps to directional lights (tone-mapped mean-shift sampling and its baselines).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="print debug messages")
    parser.add_argument("--version", action="version", version=f"envstrata {version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(f"cli.{name}").add_parser(subparsers)
        sub = subparsers.choices[name]
        sub.epilog = f"example:\n  {EXAMPLES[name]}"
        sub.formatter_class = argparse.RawDescriptionHelpFormatter  # keeps the example's line as it is
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="envstrata: %(message)s", stream=sys.stderr
    )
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
