"""``envstrata report DIR``: rebuild ``DIR/report.html`` from any result folder."""

from __future__ import annotations

from pipeline.experiments.report import write_report


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("report")
    p.add_argument("dir", metavar="DIR", help="a folder written by `envstrata sequence` or a sweep")
    p.set_defaults(func=run)


def run(args) -> int:
    print(f"report: {write_report(args.dir)}")
    return 0
