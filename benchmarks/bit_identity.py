"""Hashes of everything a refactor must leave bit-identical, through the CLI only (so the same
script runs on the trees before and after a move of modules).

    python benchmarks/bit_identity.py OUT.json            # write the hashes
    python benchmarks/bit_identity.py OUT.json --against BEFORE.json   # and compare

What is hashed: every sampler's lights (directions, power, labels) on three shared maps and two
built-in synthetic maps; `make run`'s metrics.csv without its timing columns; the renders and
ground truths (lights, a 64x32 GT and a full-resolution GT, diffuse and Phong) of `envstrata render`.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

DATA = Path(os.environ.get("ENVSTRATA_DATA", "../shared/data")) / "envmaps"
MAPS = [
    DATA / "polyhaven_1k/adams_place_bridge_1k.hdr",
    DATA / "polyhaven_1k/studio_small_03_1k.hdr",
    DATA / "probes_256/grace.hdr",
    "synthetic:sky:64",
    "synthetic:studio:64",
]
TIMING = ("time", "seconds", "_s")


def envstrata(*args: str) -> None:
    subprocess.run(
        [sys.executable, "-m", "cli", *map(str, args)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )


def npz_hash(path: Path) -> str:
    h = hashlib.sha256()
    with np.load(path) as z:
        for key in sorted(k for k in z.files if not k.startswith("timing")):  # wall times differ run to run
            h.update(key.encode())
            h.update(np.ascontiguousarray(z[key]).tobytes())
    return h.hexdigest()[:16]


def exr_hash(path: Path) -> str:
    import OpenImageIO as oiio

    return hashlib.sha256(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT).tobytes()).hexdigest()[:16]


def methods() -> list[str]:
    out = subprocess.run([sys.executable, "-m", "cli", "methods"], check=True, capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip() and not line.startswith(" ")]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--against")
    args = ap.parse_args()
    hashes: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        names = methods()
        for m in MAPS:
            for method in names:
                out = tmp / f"{Path(str(m).replace(':', '_')).stem}_{method}.npz"
                try:
                    envstrata("sample", m, "-n", 300, "--method", method, "--out", out)
                    hashes[f"lights/{out.stem}"] = npz_hash(out)
                except subprocess.CalledProcessError as e:
                    hashes[f"lights/{out.stem}"] = f"exit {e.returncode}"
        seq = tmp / "flame"
        envstrata(
            "sequence",
            "--out",
            seq,
            "-n",
            300,
            "--width",
            64,
            "--height",
            64,
            "--gt-resolution",
            "64x32",
            "--no-progress",
        )
        with open(seq / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        keep = [k for k in rows[0] if not any(t in k for t in TIMING)]
        hashes["make_run/metrics.csv"] = hashlib.sha256(
            json.dumps([[r[k] for k in keep] for r in rows]).encode()
        ).hexdigest()[:16]
        hashes["make_run/columns"] = ",".join(keep)
        grace = DATA / "probes_256/grace.hdr"
        envstrata("sample", grace, "-n", 300, "--out", tmp / "g.npz")
        for mat in ("diffuse", "phong"):
            envstrata(
                "render",
                "--scene",
                "girl",
                "--lights",
                tmp / "g.npz",
                "--envmap",
                grace,
                "--material",
                mat,
                "--width",
                64,
                "--height",
                64,
                "--out",
                tmp / f"l_{mat}.exr",
            )
            hashes[f"render/lights_{mat}"] = exr_hash(tmp / f"l_{mat}.exr")
            for res in ("64x32", "full"):
                envstrata(
                    "render",
                    "--scene",
                    "girl",
                    "--ground-truth",
                    grace,
                    "--material",
                    mat,
                    "--gt-resolution",
                    res,
                    "--width",
                    64,
                    "--height",
                    64,
                    "--no-cache",
                    "--out",
                    tmp / f"gt_{mat}_{res}.exr",
                )
                hashes[f"render/gt_{mat}_{res}"] = exr_hash(tmp / f"gt_{mat}_{res}.exr")
    Path(args.out).write_text(json.dumps(hashes, indent=1, sort_keys=True))
    print(f"{len(hashes)} hashes -> {args.out}")
    if args.against:
        before = json.loads(Path(args.against).read_text())
        diff = sorted(k for k in set(before) | set(hashes) if before.get(k) != hashes.get(k))
        for k in diff:
            print(f"DIFFERS {k}: {before.get(k)} -> {hashes.get(k)}")
        print("bit-identical" if not diff else f"{len(diff)} of {len(hashes)} differ")
        sys.exit(1 if diff else 0)


if __name__ == "__main__":
    main()
