"""Peak resident memory of sampling a map, per size: the issue-7 memory benchmark.

    python benchmarks/bench_memory.py                       # tmms at 1024x512, 2048x1024, 4096x2048
    python benchmarks/bench_memory.py --sizes 1024x512 --method median_cut

Each measurement runs in a fresh child process that loads a pre-written map (``.npy``,
float32, written by another child so that map generation does not count), imports the
pipeline and samples N lights once. The child's peak RSS is read from the kernel's
resource usage of that child (``os.wait4``, the per-child form of
``getrusage(RUSAGE_CHILDREN)``). The parent imports neither torch nor the pipeline: on
Linux a child's ``ru_maxrss`` starts at its parent's RSS at fork time, so a big parent
would inflate every figure; the child also reports its own ``VmHWM`` (/proc/self/status),
which a parent cannot inflate, and the table prints the larger of the two. A
baseline child that loads the map but does not sample gives the fixed cost, so the
table shows the sampler's own increment per pixel too; ``pipeline/core/memory.py``'s model
(``BASE_BYTES`` + pixels × ``BYTES_PER_PIXEL``) is calibrated from these figures.
The issue's target: ≤ 2 GiB at 2048x1024.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TARGET_BYTES = 2 * 1024**3  # issue 7: ≤ 2 GiB at 2048x1024

WRITER = r"""
import sys
import numpy as np
from tests.stress.corpus import large_map
np.save(sys.argv[1], large_map(int(sys.argv[2])).numpy(), allow_pickle=False)
"""

CHILD = r"""
import json, sys, time
import numpy as np
import torch
import warp  # imported by the samplers that use it; part of the fixed cost either way
from pipeline.core.memory import estimate_peak_bytes
from pipeline.samplers import sample
x = torch.from_numpy(np.load(sys.argv[1], allow_pickle=False))
method, n, do_sample = sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"
t = time.perf_counter()
if do_sample:
    params = {"cache": False} if method == "tmms" else {}
    lights = sample(x, n, method=method, **params)[0]
    assert len(lights) == n or method == "ground_truth"
seconds = time.perf_counter() - t
try:  # this process's own high-water mark, unaffected by the parent (Linux)
    status = open("/proc/self/status").read()
    hwm = int(next(l for l in status.splitlines() if l.startswith("VmHWM:")).split()[1]) * 1024
except (OSError, StopIteration):
    hwm = None
print(json.dumps({"seconds": seconds, "vmhwm_bytes": hwm,
                  "model_bytes": estimate_peak_bytes(x.shape[-2], x.shape[-1], method=method)}))
"""


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _format(n: float) -> str:
    return f"{n / 1024**3:.2f} GiB" if n >= 1024**3 else f"{n / 1024**2:.0f} MiB"


def measure(map_path: Path, method: str, n: int, do_sample: bool, timeout: float) -> dict:
    """Run one child; return its peak RSS (bytes), wall seconds of sampling and exit status."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(map_path), method, str(n), "1" if do_sample else "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_env(),
        text=True,
    )
    start = time.monotonic()
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - start > timeout:
            proc.kill()
            pid, status, usage = os.wait4(proc.pid, 0)
            break
        time.sleep(0.2)
    proc.returncode = os.waitstatus_to_exitcode(status)
    out, err = proc.communicate()
    # ru_maxrss is in KiB on Linux (bytes on macOS).
    peak = usage.ru_maxrss * (1 if sys.platform == "darwin" else 1024)
    result = {"peak_bytes": peak, "rusage_bytes": peak, "exit": proc.returncode}
    if proc.returncode == 0:
        result.update(json.loads(out.strip().splitlines()[-1]))
        result["peak_bytes"] = max(peak, result.get("vmhwm_bytes") or 0)
    else:
        result["error"] = (err.strip().splitlines() or ["killed"])[-1]
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1024x512,2048x1024,4096x2048", help="comma-separated WxH sizes")
    parser.add_argument("--method", default="tmms", help="sampler (default tmms)")
    parser.add_argument("-n", type=int, default=300, help="lights (default 300)")
    parser.add_argument("--timeout", type=float, default=3600.0, help="seconds per child (default 3600)")
    args = parser.parse_args(argv)
    torch_version = subprocess.run(
        [sys.executable, "-c", "import torch; print(torch.__version__)"], capture_output=True, text=True
    ).stdout.strip()
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} CPUs, torch {torch_version}, "
        f"CPU sampling, method {args.method}, n = {args.n}"
    )
    print(
        f"{'size':>10} {'baseline':>11} {'peak RSS':>11} {'sampler':>11} {'B/pixel':>8} {'model':>11} {'seconds':>8}  note"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.sizes.split(","):
            w, h = (int(v) for v in size.lower().split("x"))
            path = Path(tmp) / f"map_{w}x{h}.npy"
            subprocess.run([sys.executable, "-c", WRITER, str(path), str(h)], env=_env(), check=True)
            base = measure(path, args.method, args.n, False, args.timeout)
            run = measure(path, args.method, args.n, True, args.timeout)
            path.unlink()
            extra = run["peak_bytes"] - base["peak_bytes"]
            note = "" if run["exit"] == 0 else f"FAILED (exit {run['exit']}): {run.get('error', '')}"
            if (w, h) == (2048, 1024):
                note += f" target <= 2 GiB: {'met' if run['peak_bytes'] <= TARGET_BYTES else 'NOT met'}"
            print(
                f"{size:>10} {_format(base['peak_bytes']):>11} {_format(run['peak_bytes']):>11} "
                f"{_format(extra):>11} {extra / (w * h):>8.0f} {_format(run.get('model_bytes', float('nan'))):>11} "
                f"{run.get('seconds', float('nan')):>8.1f}  {note}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
