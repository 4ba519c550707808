"""The paper's Section 4 as experiments: what ``envstrata paper`` runs, and the paper's own numbers.

Each experiment is one :class:`pipeline.experiments.runner.Runner` (its own sub-folder of the
output, resumable unit by unit) built from the sweep units of :mod:`pipeline.experiments.sweeps`, or, for the two
experiments that need no renderer (Table 5's timings, the tmms ablations), a per-map loop
whose rows are committed one map at a time (:mod:`pipeline.experiments.paper_direct`).

Maps. The paper's maps are not ours; the stand-ins (``default_maps``):

- Tables 2–3, Fig. 7 (seven maps): the five 256×128 light probes and two 1024×512 maps;
- Fig. 8 (the paper's ``galileo``): the first of those;
- Table 4 (twenty maps): all thirteen shared maps; the paper renders the *tableset* here;
- Fig. 10–11 (grace_flame / readingroom / stpeters for girl / tableset / tree): grace,
  ennis and pisa;
- Table 5: the 1024×512 maps.

``--maps`` replaces every list (Fig. 10–11 then take the given maps in turn per scene).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from pipeline.core.atomic import write_text_atomic
from pipeline.samplers import methods as registered_methods

from .spec import Frame, RunSettings, compared_methods
from .sweeps import n_values, sweep_frames


def paper_methods() -> tuple[str, ...]:
    """The paper's methods (``SamplerInfo.paper_column`` set), in its tables' column order."""
    paper = [info for info in registered_methods().values() if info.in_paper]
    return tuple(info.name for info in sorted(paper, key=lambda info: info.paper_column))


def sweep_methods() -> tuple[str, ...]:
    """Every sweep's methods: the paper's, then the other compared ones in listing order (median cut,
    MCIS). Temporal methods (tmms_temporal) run in the sequence only: without a previous frame they
    repeat their base method."""
    paper = paper_methods()
    return paper + tuple(m for m in compared_methods() if m not in paper)


SCENES3 = ("girl", "tableset", "tree")

#: The repository this package runs from (a git checkout, or not).
_REPO = Path(__file__).resolve().parents[2]


def git_commit(root: Path = _REPO) -> dict | None:
    """The commit the code runs at, ``{"commit": sha, "dirty": bool}``, or None when ``root``
    is not a git checkout (an installed package) or git is missing."""
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha, "dirty": bool(status.strip())} if sha else None


def record_provenance(out: Path, machine: str) -> dict:
    """Append this invocation of ``envstrata paper`` to ``out/provenance.json``: the commit (None
    outside a git checkout), the command line, the machine, the load average and the time. A resumed
    run appends a second entry, so a folder built by two versions says so."""
    entry = {
        "commit": git_commit(),
        "argv": sys.argv[1:],
        "machine": machine,
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    path = out / "provenance.json"
    runs = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else []
    write_text_atomic(path, json.dumps([*runs, entry], indent=1))
    return entry


#: Table 3: the paper's ranks (SSIM, RMSE, MOS) per map and method, 1 = best.
PAPER_TABLE3 = {
    "campus": {
        "structured": (6, 3, 3),
        "hsw": (2, 5, 5),
        "q2tree": (5, 1, 1),
        "lightcuts": (4, 6, 4),
        "fhis": (1, 4, 6),
        "tmms": (3, 2, 2),
    },
    "galileo": {
        "structured": (5, 2, 2),
        "hsw": (4, 5, 5),
        "q2tree": (3, 1, 1),
        "lightcuts": (2, 4, 4),
        "fhis": (6, 6, 6),
        "tmms": (1, 3, 3),
    },
    "grace_flame": {
        "structured": (5, 3, 2),
        "hsw": (1, 4, 3),
        "q2tree": (4, 1, 4),
        "lightcuts": (3, 5, 5),
        "fhis": (6, 6, 6),
        "tmms": (2, 2, 1),
    },
    "kitchen": {
        "structured": (5, 1, 3),
        "hsw": (2, 5, 5),
        "q2tree": (6, 2, 1),
        "lightcuts": (4, 6, 4),
        "fhis": (3, 4, 6),
        "tmms": (1, 3, 2),
    },
    "readingroom": {
        "structured": (6, 5, 4),
        "hsw": (1, 2, 3),
        "q2tree": (3, 1, 1),
        "lightcuts": (4, 4, 2),
        "fhis": (5, 6, 6),
        "tmms": (2, 3, 5),
    },
    "rnl": {
        "structured": (6, 2, 1),
        "hsw": (2, 4, 5),
        "q2tree": (4, 1, 3),
        "lightcuts": (3, 5, 2),
        "fhis": (1, 3, 6),
        "tmms": (5, 6, 4),
    },
    "stpeters": {
        "structured": (5, 1, 3),
        "hsw": (2, 4, 4),
        "q2tree": (4, 2, 1),
        "lightcuts": (3, 5, 5),
        "fhis": (6, 6, 6),
        "tmms": (1, 3, 2),
    },
}
#: Table 4's last row: the average rank (SSIM, RMSE, MOS) over its twenty maps.
PAPER_TABLE4_AVERAGE_RANK = {
    "structured": (4.25, 2.7, 2.95),
    "hsw": (2.45, 4.1, 3.35),
    "q2tree": (4.1, 2.05, 2.15),
    "lightcuts": (4.05, 5.0, 4.85),
    "fhis": (3.7, 4.5, 4.8),
    "tmms": (2.55, 2.65, 2.9),
}
#: Table 5: seconds to sample 300 lights from a 1024×512 map (tmms: mean-shift 10.359 + the rest 2.324).
PAPER_TABLE5_S = {
    "structured": 5.303,
    "hsw": 10.287,
    "q2tree": 0.387,
    "lightcuts": 52.916,
    "fhis": 1.997,
    "tmms": 10.359 + 2.324,
}
PAPER_MACHINE = "3.0 GHz Intel Core i5, 4 cores, 8 GB (structured and HSW in Matlab, the rest C/C++)"

#: The tmms ablations of the report: one change each from today's tmms (see pipeline/samplers/tmms.py).
ABLATIONS = {
    "tmms": {},
    **{
        f"{key}={value}": {key: value}
        for key, value in (("placement", "centre"), ("grid", 1), ("fusion", "bounded"), ("prune", "colour"))
    },
    "tonemap=False h_r=1": {"tonemap": False, "h_r": 1.0},
    # tmms_paper's lights (the paper's pipeline as stated: pipeline/samplers/tmms_paper.py)
    "tmms_paper (h_r=0.03 placement=centre)": {"h_r": 0.03, "placement": "centre"},
    # tmms_paper's segmentation with tmms's placement: which of tmms_paper's two changes costs what
    "h_r=0.03": {"h_r": 0.03},
    "extra_split=False": {"extra_split": False},
}

#: Fig. 6's material: Phong ks = 0.6, ns = 10.
FIG6_MATERIAL = "phong ks=0.6 ns=10"


@dataclass
class PaperConfig:
    """Sizes and counts of one ``envstrata paper`` run (the paper's protocol, or ``quick``)."""

    quick: bool = False
    width: int = 256
    height: int = 256
    gt_resolution: "str | tuple[int, int]" = "full"
    angles: int = 36
    views: int = 20
    n_range: str = "80:400:20"
    runs: int = 10
    n: int = 300
    jod: bool = True
    seed: int = 0
    sequence: str = "synthetic:flame:128"
    sequence_frames: int | None = None
    #: Table 1's materials to run (their ``material`` labels); None: all thirteen.
    materials: tuple[str, ...] | None = None
    #: How the renders shade the lights: "delta" (the paper's) or "lobe".
    light_model: str = "delta"
    #: Sample for each experiment's scene and view (``--scene-aware``; the timing and
    #: ablation experiments, which render nothing, stay scene-blind).
    scene_aware: bool = False
    #: Sampler parameters per method (``--param``), for every experiment that runs the method.
    sampler_params: dict = field(default_factory=dict)

    @classmethod
    def for_mode(cls, quick: bool) -> "PaperConfig":
        if not quick:
            return cls()
        # --quick: 4 rotations, 3 views, N in {80, 300}, 32x32 renders against a 32x16 GT, no JOD, 4 materials.
        return cls(
            quick=True,
            width=32,
            height=32,
            gt_resolution=(32, 16),
            angles=4,
            views=3,
            n_range="80:300:220",
            runs=2,
            jod=False,
            sequence="synthetic:flame:16",
            sequence_frames=6,
            materials=("diffuse", "phong ks=0.3 ns=10", FIG6_MATERIAL, "phong ks=0.9 ns=100"),
        )


@dataclass
class Experiment:
    """One sub-folder of the output: a run's settings and units, and what the paper calls it."""

    name: str
    paper: str
    settings: RunSettings
    frames: list[Frame]
    columns: dict = field(default_factory=dict)  # added to every row when the tables gather them


def default_maps(available: list[str]) -> dict[str, list[str]]:
    """The stand-ins for the paper's maps (module docstring), from the manifest names ``available``."""
    probes = [m for m in ("grace", "ennis", "pisa", "uffizi", "wells") if m in available]
    large = [m for m in available if m not in probes]
    seven = (probes + large)[:7]
    return {
        "seven": seven,
        "all": list(available),
        "fig8": seven[:1],
        "views": [m for m in ("grace", "ennis", "pisa") if m in available] or seven[:3],
        "timing": large or seven,
    }


def _settings(config: PaperConfig, scene: str, methods, x_column: str, **extra) -> RunSettings:
    methods = list(methods)
    return RunSettings(
        scene=scene,
        n=config.n,
        methods=methods,
        width=config.width,
        height=config.height,
        gt_resolution=config.gt_resolution,
        view=0,
        seed=config.seed,
        jod=config.jod,
        light_model=config.light_model,
        x_column=x_column,
        temporal=False,
        lighting_error=True,
        scene_aware=config.scene_aware,
        sampler_params={m: dict(p) for m, p in config.sampler_params.items() if m in methods},
        **extra,
    )


def experiments(
    config: PaperConfig, maps: dict[str, list[tuple[str, torch.Tensor]]], sequence: list[Frame]
) -> list[Experiment]:
    """Every rendered experiment of Section 4, in the report's order. ``maps`` holds the loaded
    maps of each list of :func:`default_maps` ("seven", "all", "views"); ``sequence`` the frames
    of Fig. 12–13."""
    materials = [
        f
        for f in sweep_frames("materials", maps["seven"])[0]
        if config.materials is None or f.columns["material"] in config.materials
    ]
    out = [
        Experiment("materials", "Table 2, Fig. 6", _settings(config, "ball", sweep_methods(), "material"), materials),
        Experiment(
            "rotation",
            "Table 3, Fig. 7, Fig. 8",
            _settings(config, "girl", sweep_methods(), "angle"),
            sweep_frames("rotation", maps["seven"], angles=config.angles)[0],
        ),
        Experiment(
            "maps",
            "Table 4",
            _settings(config, "tableset", sweep_methods(), ""),
            [Frame(name, lambda x=x: x, columns={"map": name}) for name, x in maps["all"]],
        ),
    ]
    views = maps["views"]
    for k, scene in enumerate(SCENES3):
        chosen = [views[k % len(views)]]
        out.append(
            Experiment(
                f"viewpoint_{scene}",
                "Fig. 10",
                _settings(config, scene, sweep_methods(), "view"),
                sweep_frames("viewpoint", chosen, views=config.views)[0],
                columns={"scene": scene},
            )
        )
    for k, scene in enumerate(SCENES3):
        chosen = [views[k % len(views)]]
        out.append(
            Experiment(
                f"samples_{scene}",
                "Fig. 11",
                _settings(config, scene, sweep_methods(), "n", runs=config.runs),
                sweep_frames("samples", chosen, counts=n_values(config.n_range))[0],
                columns={"scene": scene},
            )
        )
    seq = _settings(config, "girl", compared_methods(temporal=True), "")
    seq.temporal = True
    out.append(Experiment("sequence", "Fig. 12, Fig. 13", seq, sequence))
    return out
