"""Copy an ``envstrata paper`` folder's checkable outputs into docs/paper_run/.

    python docs/paper_run/collect.py RUN_DIR [--dest docs/paper_run] [--protocol "full: envstrata paper"]
    python docs/paper_run/collect.py QUICK_RUN_DIR --dest docs/paper_run/quick --protocol "reduced: --quick"

Copies ``RUN_DIR/tables/*.csv`` to ``DEST/tables/``, ``tables/claims.csv`` to ``DEST/claims.csv``,
``timing/maps/*.csv`` (Table 5 per map, with each row's CPU seconds, threads and stage seconds) to
``DEST/timing_maps/``, and writes ``DEST/timing.json``: every experiment's ``timing.json``, the run's
``provenance.json`` (commit, command line, machine, load average per invocation), the
protocol label and ``finished``: per rendered experiment, the frames its ``metrics.csv`` holds
for every method (a run stopped part-way is tabled from these, so the count says how far it
got). Prints the README's verdict table (markdown), made from claims.csv, which
``tests/experiments/test_paper_run_docs.py`` checks against the committed claims.csv.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path


def verdict_table(claims: Path) -> str:
    with open(claims, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    lines = ["| claim | method | axis | verdict | numbers |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['claim']} | {r['method']} | {r['axis']} | {r['verdict']} | {r['numbers']} |" for r in rows]
    return "\n".join(lines)


def finished(run: Path) -> dict[str, dict]:
    """Per experiment with a ``metrics.csv``: its rows, methods and the frames every method has."""
    out = {}
    for metrics in sorted(run.glob("*/metrics.csv")):
        with open(metrics, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        frames: dict[str, set[str]] = {}
        for r in rows:
            frames.setdefault(r["method"], set()).add(r["frame"])
        common = set.intersection(*frames.values()) if frames else set()
        out[metrics.parent.name] = {"rows": len(rows), "methods": len(frames), "frames_of_every_method": len(common)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--dest", type=Path, default=Path(__file__).resolve().parent)
    ap.add_argument("--protocol", default="full: envstrata paper")
    args = ap.parse_args()
    (args.dest / "tables").mkdir(parents=True, exist_ok=True)
    for table in sorted((args.run / "tables").glob("*.csv")):
        shutil.copyfile(table, args.dest / "tables" / table.name)
    shutil.copyfile(args.run / "tables" / "claims.csv", args.dest / "claims.csv")
    # Table 5 per map: wall and CPU seconds, threads, load and the stage seconds of each row
    (args.dest / "timing_maps").mkdir(exist_ok=True)
    for per_map in sorted((args.run / "timing" / "maps").glob("*.csv")):
        shutil.copyfile(per_map, args.dest / "timing_maps" / per_map.name)
    timing = {
        "protocol": args.protocol,
        "provenance": json.loads((args.run / "provenance.json").read_text(encoding="utf-8")),
        "finished": finished(args.run),
        "experiments": {
            p.parent.name: json.loads(p.read_text(encoding="utf-8")) for p in sorted(args.run.glob("*/timing.json"))
        },
    }
    (args.dest / "timing.json").write_text(json.dumps(timing, indent=1) + "\n", encoding="utf-8")
    print(verdict_table(args.dest / "claims.csv"))


if __name__ == "__main__":
    main()
