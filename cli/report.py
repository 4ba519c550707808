"""``envstrata report DIR``: rebuild ``DIR/report.html`` from any result folder."""

from __future__ import annotations

from pipeline.core.errors import EnvstrataError
from pipeline.experiments.report import write_report
from pipeline.experiments.report_inputs import check_report_inputs
from pipeline.experiments.result_folder import ResultFolder


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("report")
    p.add_argument("dir", metavar="DIR", help="a folder written by `envstrata sequence` or a sweep")
    p.set_defaults(func=run)


def run(args) -> int:
    folder = ResultFolder(args.dir)
    if not folder.root.is_dir():
        raise EnvstrataError(f"{folder.root}: no such folder")
    with folder.lock():  # not while a run writes the folder
        check_report_inputs(folder.root)  # a damaged file is one line naming it; report.html is left as it is
        print(f"report: {write_report(folder.root)}")
    return 0
