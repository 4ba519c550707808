"""``envstrata methods``: every sampling method with its one-line description and reference."""

from __future__ import annotations

from pipeline import samplers


def describe_methods() -> str:
    """One block per registered sampler: name, description, reference, estimator flags."""
    lines = []
    for info in samplers.methods().values():
        flags = []
        if info.in_paper:
            flags.append("in the paper")
        if info.is_reference:
            flags.append("the reference, not compared")
        if info.temporal:
            flags.append("temporal: sequences only")
        if not info.conserves_power:
            flags.append("total power in expectation only")
        if info.randomised:
            flags.append("randomised: takes --seed")
        suffix = f" ({'; '.join(flags)})" if flags else ""
        lines.append(f"{info.name:<14}{info.description}{suffix}")
        lines.append(f"{'':<14}ref: {info.reference}")
    return "\n".join(lines)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("methods")
    p.set_defaults(func=run)


def run(args) -> int:
    print(describe_methods())
    return 0
