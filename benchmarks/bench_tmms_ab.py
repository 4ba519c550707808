"""tmms per stage, in CPU seconds, with another tree's ``pipeline`` (before) against this tree's
(after), interleaved in one process (before, after, after, before, …), median of R runs, on the
1024×512 maps; and whether the lights are bit-identical.

The other tree's whole ``pipeline`` package is copied into a temporary folder as
``before_pipeline`` (its imports of ``pipeline`` renamed) and imported beside this one, so that
every stage (the tone map and the lights included) runs as that tree has it, on the same machine
at the same load. Printed with the load average: CPU seconds are less inflated by other
processes than wall times, not free of them. "other" is the total less the stages listed (the
input checks, the canonical seam, the content hash, the per-pixel terms).

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_tmms_ab.py --before ../main [--repeat 3]
"""

import argparse
import hashlib
import importlib
import os
import re
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

STAGES = {  # column: (module, function) of every call timed into it, relative to the package (where it has it)
    "tonemap": [("samplers.tmms", "tone_map"), ("samplers._tmms_segment", "tone_map")],
    "meanshift": [("numerics.meanshift", "mean_shift_segments")],
    "prune": [("numerics.strata", "split_disconnected"), ("numerics.strata", "prune")],
    "alg1": [("numerics.strata", "adaptive_split")],
    "split_to_n": [("numerics.strata", "split_to_count")],
    "merge": [("numerics.strata", "adaptive_merge")],
    "lights": [("samplers.tmms", "lights_at_seam")],
}
COLUMNS = [*STAGES, "other", "total"]
T: dict[str, float] = {}


def before_package(tree: Path) -> str:
    """Copy ``tree``'s pipeline package as ``before_pipeline`` into a temporary folder on sys.path."""
    tmp = Path(tempfile.mkdtemp())
    shutil.copytree(tree / "pipeline", tmp / "before_pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    for path in (tmp / "before_pipeline").rglob("*.py"):
        text = path.read_text()
        path.write_text(re.sub(r"\b(from|import) pipeline\b", r"\1 before_pipeline", text))
    sys.path.insert(0, str(tmp))
    return "before_pipeline"


def timed(module, name: str, label: str) -> None:
    f = getattr(module, name)

    def g(*a, **k):
        c = time.process_time()
        r = f(*a, **k)
        T[label] = T.get(label, 0.0) + time.process_time() - c
        return r

    setattr(module, name, g)


def digest(lights) -> str:
    h = hashlib.sha256()
    for t in (lights.directions, lights.power, lights.labels, lights.sharpness):
        if t is not None:
            h.update(t.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="the other tree (its pipeline package is 'before')")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--maps", type=int, default=8)
    ap.add_argument("--n", type=int, default=300)
    args = ap.parse_args()
    packages = {True: before_package(Path(args.before)), False: "pipeline"}
    run = {}
    for old, package in packages.items():
        for label, calls in STAGES.items():
            for module, name in calls:
                try:
                    found = importlib.import_module(f"{package}.{module}")
                except ImportError:  # a tree without that module
                    continue
                if hasattr(found, name):
                    timed(found, name, label)
        samplers = importlib.import_module(f"{package}.samplers")
        tmms = importlib.import_module(f"{package}.samplers.tmms")
        run[old] = (samplers.sample, tmms.clear_cache)
        synthetic = importlib.import_module(f"{package}.core.synthetic")
        samplers.sample(synthetic.sky_with_sun(64), 40)  # compile / load every warp kernel before timing
    from pipeline.core import data, hdr_io

    print(f"load {os.getloadavg()}; CPU seconds (process_time, all threads), median of {args.repeat}, N = {args.n}")
    print(f"{'map':22s}{'':7s}" + "".join(f"{c:>11s}" for c in COLUMNS))
    tot = {True: [], False: []}
    med_all = {True: [], False: []}
    same = True
    for name in data.names((1024, 512))[: args.maps]:
        x = hdr_io.load(data.resolve(name))
        runs = {True: [], False: []}
        digests = {}
        for r in range(args.repeat):
            for old in (True, False) if r % 2 == 0 else (False, True):
                sample, clear_cache = run[old]
                T.clear()
                clear_cache()
                c = time.process_time()
                digests[old] = digest(sample(x, args.n, method="tmms")[0])
                T["total"] = time.process_time() - c
                T["other"] = T["total"] - sum(T.get(s, 0.0) for s in STAGES)
                runs[old].append(dict(T))
        same &= digests[True] == digests[False]
        for old in (True, False):
            med = {c: statistics.median(r.get(c, 0.0) for r in runs[old]) for c in COLUMNS}
            tot[old].append(med["total"])
            med_all[old].append(med)
            print(
                f"{name:22s}{'before' if old else 'after':7s}" + "".join(f"{med[c]:11.3f}" for c in COLUMNS),
                f"load {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    for old in (True, False):
        stages = "".join(f"{statistics.median(m[c] for m in med_all[old]):11.3f}" for c in COLUMNS)
        print(f"{'median':22s}{'before' if old else 'after':7s}{stages}")
    ratio = statistics.median(b / a for b, a in zip(tot[True], tot[False]))
    print(
        f"before: median total CPU {statistics.median(tot[True]):.3f} s per frame, max {max(tot[True]):.3f}; "
        f"after: {statistics.median(tot[False]):.3f} s, max {max(tot[False]):.3f}; median ratio before/after {ratio:.2f}x"
    )
    print("lights bit-identical on every map" if same else "LIGHTS DIFFER", "; load", os.getloadavg())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
