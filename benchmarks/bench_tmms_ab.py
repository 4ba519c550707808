"""tmms per stage, in CPU seconds, with another tree's ``pipeline/numerics`` (before) against this
tree's (after), interleaved in one process (before, after, after, before, …), median of R runs, on
the 1024×512 maps; and whether the lights are bit-identical.

The other tree's numerics are copied into a temporary package and swapped in under tmms (its
steps 2–3; the tone map and the lights are this tree's in both), so that both run on the same
machine at the same load. Printed with the load average: CPU seconds are less inflated by other
processes than wall times, not free of them.

Run:  ENVSTRATA_DATA=../shared/data python benchmarks/bench_tmms_ab.py --before ../main [--repeat 3]
"""

import argparse
import hashlib
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--before", required=True, help="the other tree (its pipeline/numerics is 'before')")
ap.add_argument("--repeat", type=int, default=3)
ap.add_argument("--maps", type=int, default=8)
args = ap.parse_args()
tmp = tempfile.mkdtemp()
shutil.copytree(Path(args.before) / "pipeline" / "numerics", Path(tmp) / "oldnum")
sys.path.insert(0, tmp)
import oldnum.meanshift  # noqa: E402
import oldnum.strata  # noqa: E402

from pipeline.core import data, hdr_io  # noqa: E402
from pipeline.core.synthetic import sky_with_sun  # noqa: E402
from pipeline.numerics import meanshift, strata  # noqa: E402
from pipeline.samplers import sample, tmms  # noqa: E402

T = {}


def timed(mod, name, label):
    f = getattr(mod, name)

    def g(*a, **k):
        c = time.process_time()
        r = f(*a, **k)
        T[label] = T.get(label, 0) + time.process_time() - c
        return r

    setattr(mod, name, g)


for st, ms in ((strata, meanshift), (oldnum.strata, oldnum.meanshift)):
    timed(ms, "mean_shift_segments", "meanshift")
    timed(st.PixelData, "from_radiance", "pixeldata")
    timed(st, "split_disconnected", "prune")
    timed(st, "prune", "prune")
    timed(st, "adaptive_split", "alg1")
    timed(st, "split_to_count", "split_to_n")
    timed(st, "adaptive_merge", "merge")
timed(tmms, "tone_map", "tonemap")
timed(tmms, "lights_at_seam", "lights")


def use(old):
    tmms.strata = oldnum.strata if old else strata
    tmms.meanshift = oldnum.meanshift if old else meanshift


for old in (True, False):
    use(old)
    sample(sky_with_sun(64), 40)
reps = args.repeat


def digest(lights) -> str:
    h = hashlib.sha256()
    for t in (lights.directions, lights.power, lights.labels, lights.sharpness):
        if t is not None:
            h.update(t.detach().cpu().numpy().tobytes())
    return h.hexdigest()


cols = ["tonemap", "meanshift", "pixeldata", "prune", "alg1", "split_to_n", "merge", "lights", "total"]
print(f"load {os.getloadavg()}; CPU seconds (process_time, all threads), median of {reps}")
print(f"{'map':22s}{'':7s}" + "".join(f"{c:>11s}" for c in cols))
tot = {True: [], False: []}
same = True
for n in data.names((1024, 512))[: args.maps]:
    x = hdr_io.load(data.resolve(n))
    runs = {True: [], False: []}
    digests = {}
    for r in range(reps):
        for old in (True, False) if r % 2 == 0 else (False, True):
            use(old)
            T.clear()
            tmms.clear_cache()
            c = time.process_time()
            digests[old] = digest(sample(x, 300, method="tmms")[0])
            T["total"] = time.process_time() - c
            runs[old].append(dict(T))
    same &= digests[True] == digests[False]
    for old in (True, False):
        med = {c: statistics.median(r.get(c, 0) for r in runs[old]) for c in cols}
        tot[old].append(med["total"])
        print(
            f"{n:22s}{'before' if old else 'after':7s}" + "".join(f"{med[c]:11.3f}" for c in cols),
            f"load {os.getloadavg()[0]:.1f}",
            flush=True,
        )
for old in (True, False):
    print(
        f"{'before' if old else 'after'}: median total CPU {statistics.median(tot[old]):.3f} s per frame, max {max(tot[old]):.3f}"
    )
print("lights bit-identical on every map" if same else "LIGHTS DIFFER", "; load", os.getloadavg())
