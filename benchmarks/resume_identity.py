"""Kill and resume at every frame (issue 24's target): a 12-frame time sequence, all nine
methods, SIGKILLed once the first K frames are complete (K = 1..11, the kill landing inside
frame K+1's work) and resumed with another ``--batch``, must give the ``metrics.csv`` (timing
columns aside) and lights files of an unbroken run.

    PYTHONPATH=. python benchmarks/resume_identity.py [--frames 12] [--work DIR]

Prints one line per stop point and exits 1 when any differs. Tiny sizes (16x16 renders,
n = 6, a 16x8 ground truth): a few minutes on a laptop, most of it process start-up.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TIMING = ("sample_s", "render_s")


def child(out: str, frames: int, batch: int) -> None:
    """One run, in this process: what a killed and a resumed ``envstrata sequence`` do."""
    from cli.common import frame_sources
    from pipeline.experiments.runner import Runner
    from pipeline.experiments.spec import RunSettings, compared_methods

    settings = RunSettings(
        scene="ball",
        n=6,
        methods=list(compared_methods(temporal=True)),
        width=16,
        height=16,
        gt_resolution=(16, 8),
        jod=False,
    )
    Runner(out, settings, cache_dir=Path(out).parent / "gt").run(
        frame_sources("synthetic:flame:8")[:frames], batch, progress=False
    )


def start(out: Path, frames: int, batch: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, "--child", str(out), str(frames), str(batch)])


def results(out: Path) -> dict:
    with open(out / "metrics.csv", newline="") as fh:
        rows = [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(fh)]
    lights = {}
    for path in sorted((out / "lights").rglob("*.json")):
        data = json.loads(path.read_text())
        data.pop("timing_s", None)
        lights[str(path.relative_to(out))] = data
    return {"rows": rows, "lights": lights}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--work", type=Path, help="working folder (default: a temporary one)")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]), int(args.child[2]))
        return 0
    work = args.work or Path(tempfile.mkdtemp(prefix="resume_identity_"))
    work.mkdir(parents=True, exist_ok=True)
    if start(work / "unbroken", args.frames, 4).wait():
        return 1
    reference = results(work / "unbroken")
    failures = 0
    for k in range(1, args.frames):
        out = work / f"stop{k:02d}"
        killed_batch, resumed_batch = 1 + k % 4, 1 + (k + 1) % 4
        proc = start(out, args.frames, killed_batch)
        while len(list((out / "frames").glob("*.manifest.json"))) < k and proc.poll() is None:
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done = len(list((out / "frames").glob("*.manifest.json")))
        start(out, args.frames, resumed_batch).wait()
        same = results(out) == reference
        failures += not same
        print(
            f"killed after {done:2d} complete frame(s) (--batch {killed_batch}), resumed with --batch "
            f"{resumed_batch}: {'identical' if same else 'DIFFERENT'}",
            flush=True,
        )
    print(f"{args.frames - 1 - failures} of {args.frames - 1} stop points identical to the unbroken run")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
