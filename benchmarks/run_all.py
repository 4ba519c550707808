"""Every performance benchmark in one run, and one table of them: the README's Performance table.

Each benchmark runs as a child process at its README size (``--quick``: a small size, for a
smoke run or a busy machine). Per benchmark the table gives the wall seconds, the CPU seconds
of the child (user + system, all threads), the load average before and after, the exit
status and the benchmark's own last line (its headline figure); above it, the machine. On a
machine with a CUDA device, benchmarks that take ``--device`` run again there and fill a GPU
column; elsewhere the table says the GPU was not measured.

    ENVSTRATA_DATA=../shared/data python benchmarks/run_all.py --out out/bench   # README sizes (an idle machine: an hour)
    ENVSTRATA_DATA=../shared/data python benchmarks/run_all.py --quick --out out/bench
    ... --readme README.md     # also rewrite the README's block between the run_all markers
    ... --only tmms,batch      # some of them

Writes OUT/run_all.md (the table) and OUT/run_all.csv (one row per benchmark and device).
"""

from __future__ import annotations

import argparse
import csv
import datetime
import os
import platform
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
BEGIN, END = "<!-- run_all:begin -->", "<!-- run_all:end -->"


@dataclass(frozen=True)
class Bench:
    """One benchmark: its script, arguments at the README size and at --quick, what it measures."""

    name: str
    script: str
    full: tuple[str, ...]
    quick: tuple[str, ...]
    what: str
    device_flag: bool = False  # takes --device cpu|cuda
    headline: tuple[str, ...] = (
        "",
    )  # the headline: the last line holding each of these, joined (default: the last line)


BENCHES = (
    Bench(
        "tmms",
        "bench_tmms.py",
        ("--repeat", "3"),
        ("--maps", "2", "--no-scaling"),
        "tmms per 1024×512 frame, N = 300, per stage, 8 maps, and its scaling with resolution (quick: 2 maps)",
        headline=("median total",),
    ),
    Bench(
        "baselines",
        "bench_baselines.py",
        ("--map", "adams_place_bridge"),
        ("--map", "adams_place_bridge", "--repeats", "1"),
        "every other sampler, adams_place_bridge 1024×512, N = 300",
        device_flag=True,
        headline=tuple(f"{m} " for m in ("median_cut", "structured", "q2tree", "hsw", "lightcuts", "fhis", "mcis")),
    ),
    Bench(
        "temporal",
        "bench_temporal.py",
        ("cost",),
        ("cost", "--frames", "4"),
        "tmms_temporal against tmms per frame, 1024×512, 16 frames (quick: 4)",
        headline=("flame ", "turning "),
    ),
    Bench(
        "batch",
        "bench_batch.py",
        (),
        ("--frames", "4", "--batches", "1,4", "--height", "128"),
        "per-frame time in batches B = 1, 4, 16 of 1024×512 frames (quick: 4 frames of 256×128, B = 1, 4)",
        headline=tuple(f"{m} B={b} " for m in ("tmms", "tmms_temporal") for b in (4, 16)),
    ),
    Bench(
        "render",
        "bench_render.py",
        ("--device", "cpu"),
        ("--size", "64", "--repeats", "1", "--gt-levels", "64x32", "--full", "128x64"),
        "girl 256² under 300 lights, GT levels, the exact full GT of a 1024×512 map "
        "(quick: 64², the full GT of a 128×64 map)",
        device_flag=True,
        headline=("diffuse: render", "diffuse, first of the view", "diffuse, another map", "peak resident"),
    ),
    Bench(
        "memory",
        "bench_memory.py",
        (),
        ("--sizes", "1024x512"),
        "tmms peak memory at 1024×512, 2048×1024, 4096×2048 (quick: 1024×512)",
    ),
    Bench(
        "lobe_time",
        "bench_lobe_time.py",
        (),
        ("--size", "64"),
        "lobe against delta render time, 256² (quick: 64²)",
        headline=("ball diffuse", "ball phong", "girl diffuse", "girl phong"),
    ),
)


def _cuda() -> bool:
    try:
        import torch

        return torch.cuda.is_available()
    except ImportError:
        return False


def run_one(bench: Bench, quick: bool, device: str | None, log: Path, timeout: float) -> dict:
    """Run one benchmark as a child; its output goes to ``log``."""
    args = list(bench.quick if quick else bench.full)
    if device is not None:
        if "--device" in args:
            args[args.index("--device") + 1] = device
        else:
            args += ["--device", device]
    cmd = [sys.executable, str(HERE / bench.script), *args]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0, wall = os.getloadavg()[0], time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        status, out = proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as e:
        partial = e.stdout or ""
        status, out = "timeout", partial.decode(errors="replace") if isinstance(partial, bytes) else partial
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    log.write_text(" ".join(cmd) + "\n\n" + out)
    return dict(
        benchmark=bench.name,
        device=device or "cpu",
        args=" ".join(args),
        wall_s=round(wall, 1),
        cpu_s=round((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), 1),
        load_before=round(load0, 2),
        load_after=round(os.getloadavg()[0], 2),
        status=status,
        headline=headline(bench, out),
        what=bench.what,
    )


def headline(bench: Bench, output: str) -> str:
    """The benchmark's headline: the last line of ``output`` holding each of its keys, joined."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    picked = [[line for line in lines if key in line][-1:] for key in bench.headline]
    return "; ".join(" ".join(p[0].split()) for p in picked if p)[:400]


def retable(out: Path) -> list[dict]:
    """The rows of an earlier run (OUT/run_all.csv), each headline taken again from its log."""
    with open(out / "run_all.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    benches = {b.name: b for b in BENCHES}
    for r in rows:
        for key in ("wall_s", "cpu_s", "load_before", "load_after"):
            r[key] = float(r[key])
        r["status"] = int(r["status"]) if r["status"].lstrip("-").isdigit() else r["status"]
        tag = r["benchmark"] + ("" if r["device"] == "cpu" else f"_{r['device']}")
        log = (out / f"{tag}.log").read_text()
        r["headline"], r["what"] = headline(benches[r["benchmark"]], log), benches[r["benchmark"]].what
    return rows


def machine() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    return (
        f"{platform.system()} {cpu}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"torch {torch.__version__} ({torch.get_num_threads()} threads)"
    )


def table(rows: list[dict], quick: bool, cuda: bool, when: datetime.datetime | None = None) -> str:
    """The markdown block: machine, date (``when``, default now), size, and one row per benchmark."""
    when = when or datetime.datetime.now(datetime.timezone.utc)
    gpu = {r["benchmark"]: r for r in rows if r["device"] == "cuda"}
    head = [
        f"`python benchmarks/run_all.py{' --quick' if quick else ''}` on "
        f"{when:%Y-%m-%d %H:%M} UTC, {machine()}"
        + ("" if not quick else "; --quick sizes (a smoke run, not the README sizes)"),
        "",
        "Wall and CPU seconds are the whole benchmark's (CPU: the child's user + system time, all threads); "
        "load is the 1-minute load average before → after (other processes inflate wall times, and CPU "
        "seconds somewhat). The last column is the benchmark's own last line; its log has the rest.",
        "",
        "GPU: "
        + ("measured (the GPU column: wall seconds with --device cuda)" if cuda else "not measured (no CUDA device)"),
        "",
    ]
    cols = ["benchmark", "what", "wall s", "CPU s", "load", "status"] + (["GPU wall s"] if cuda else []) + ["headline"]
    lines = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for r in (r for r in rows if r["device"] == "cpu"):
        cells = [
            r["benchmark"],
            r["what"],
            f"{r['wall_s']:.1f}",
            f"{r['cpu_s']:.1f}",
            f"{r['load_before']:.1f} → {r['load_after']:.1f}",
            str(r["status"]),
        ]
        if cuda:
            g = gpu.get(r["benchmark"])
            cells.append(f"{g['wall_s']:.1f}" if g else "n/a (CPU only)")
        cells.append("`" + r["headline"].replace("|", "/").replace("`", "'") + "`")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(head + lines) + "\n"


def rewrite_readme(readme: Path, block: str) -> None:
    """Replace what lies between the run_all markers of ``readme`` by ``block``."""
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{readme}: no {BEGIN} … {END} block to rewrite")
    lo, hi = text.index(BEGIN) + len(BEGIN), text.index(END)
    readme.write_text(text[:lo] + "\n" + block + text[hi:])


def write(rows: list[dict], out: Path, quick: bool, cuda: bool, readme: str | None, when=None) -> None:
    """The table (OUT/run_all.md, and the README block with ``readme``) and OUT/run_all.csv of ``rows``."""
    block = table(rows, quick, cuda, when)
    (out / "run_all.md").write_text(block)
    with open(out / "run_all.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    if readme:
        rewrite_readme(Path(readme), block)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--out", default="out/run_all", help="folder of the table, the CSV and the logs")
    ap.add_argument("--only", default="", help="comma-separated benchmark names: " + ",".join(b.name for b in BENCHES))
    ap.add_argument("--readme", default=None, help="rewrite this README's run_all block")
    ap.add_argument("--timeout", type=float, default=7200.0, help="seconds per benchmark")
    ap.add_argument("--retable", action="store_true", help="run nothing: the table again from OUT's CSV and logs")
    args = ap.parse_args()
    if args.retable:
        rows, out = retable(Path(args.out)), Path(args.out)
        logs = [out / f"{r['benchmark']}{'' if r['device'] == 'cpu' else '_' + r['device']}.log" for r in rows]
        when = datetime.datetime.fromtimestamp(max(p.stat().st_mtime for p in logs), datetime.timezone.utc)
        write(rows, out, args.quick, any(r["device"] == "cuda" for r in rows), args.readme, when)
        return 0
    chosen = [b for b in BENCHES if not args.only or b.name in args.only.split(",")]
    unknown = set(filter(None, args.only.split(","))) - {b.name for b in BENCHES}
    if unknown:
        print(f"unknown benchmarks: {', '.join(sorted(unknown))}")
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cuda = _cuda()
    rows = []
    for bench in chosen:
        for device in [None] + (["cuda"] if cuda and bench.device_flag else []):
            tag = bench.name + ("" if device is None else f"_{device}")
            row = run_one(bench, args.quick, device, out / f"{tag}.log", args.timeout)
            rows.append(row)
            print(
                f"{tag:14s} wall {row['wall_s']:8.1f} s  cpu {row['cpu_s']:8.1f} s  load {row['load_before']:.1f} → "
                f"{row['load_after']:.1f}  status {row['status']}  | {row['headline'][:100]}",
                flush=True,
            )
            write(rows, out, args.quick, cuda, args.readme)  # after each benchmark: a stopped run keeps what finished
    print(f"{len(rows)} runs -> {out / 'run_all.md'}, {out / 'run_all.csv'}")
    return 0 if all(r["status"] == 0 for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
