"""The paper's sampler as the paper states it ("tmms_paper"), beside the tuned ``tmms``.

Feng et al., "Tone-Mapped Mean-shift Based Environment Map Sampling", IEEE TVCG 2016,
Section 3: the adaptive mean-shift *over-segments* the tone-mapped map ("yielding
oversegmented strata"), pruning joins fragments below ζ to a neighbour, Algorithm 1 splits
the regions of large Γ, and Algorithm 2 merges "until the user-set sample number is
reached". The same code as :mod:`pipeline.samplers.tmms` (its steps, stage switches and
:class:`~pipeline.samplers.tmms.StageStats`), with these defaults:

- ``h_r = 0.03`` (tmms: 0.2, tuned on the 13 shared maps). 0.03 over-segments: 681–31,464
  mean-shift segments per shared map, 1,344–16,553 regions after Algorithm 1, so Algorithm 2,
  not tmms's extra split to N (not in the paper), brings every shared map to N = 100 and
  N = 300 (README, "The paper's method as stated"). The paper gives no h_r for the adaptive
  clustering (only (h_s, h_r) = (7, 6) for the classical one of its Fig. 1).
- ``placement = "centre"``: "we collapse all the pixels within a stratum to a directional
  light source located at the center, by integrating pixel intensities" read literally —
  the light at the stratum's centre (the solid-angle-weighted mean direction, moved into
  the stratum where it falls outside), its power the integrated radiance. tmms reads the
  sentence as the intensity-weighted centre (``"energy"``).

Choices the paper leaves open, taken as tmms takes them: the mean-shift block grid 2 (the
paper clusters with EDISON, whose speed-up levels also skip pixels; ``grid=1`` seeds every
pixel), h_s = 1.5 px, the Gaussian kernel truncated at 3σ, chained mode fusion of touching
pixels (as EDISON fuses regions), ζ = 0.0004 sr with the fragment joining the neighbour of
longest shared boundary, α = 2, ε = 1 % relative change of Γ_a, Hochbaum–Shmoys k-centre on
pixel directions for the split, Eq. 4's exposure ρ = −2, 4-connected regions on the sphere.
Where Algorithm 1 leaves fewer regions than N (never on the shared maps at N ≤ 300; but on
smooth or flat maps such as the built-in sky and studio, on small maps and at large N), the
paper says nothing: the extra split to N runs as a fallback, and ``lights.stats.extra_split``
says how many regions it made.

Parameters: those of :class:`~pipeline.samplers.tmms.TmmsParams` (the table of
:mod:`pipeline.samplers.tmms`), with these defaults changed:

    ============== ===== ============ ==========================================================
    name           type  default      meaning
    ============== ===== ============ ==========================================================
    h_r            float 0.03         mean-shift range bandwidth σ (tone-mapped units)
    placement      str   "centre"     light direction, "centre" or "energy" (as tmms)
    ============== ===== ============ ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .base import register
from .tmms import TmmsParams, sample_tmms

#: tmms_paper's range bandwidth: over-segments every shared map (module docstring).
PAPER_H_R = 0.03


@dataclass(frozen=True)
class TmmsPaperParams(TmmsParams):
    """tmms's parameters with the paper's defaults (module docstring)."""

    METHOD: ClassVar[str] = "tmms_paper"

    h_r: float = PAPER_H_R
    placement: str = "centre"


def sample_tmms_paper(batch, n: int, *, seed: int = 0, params: TmmsPaperParams = TmmsPaperParams()):
    """Exactly ``n`` lights per frame of ``batch``: :func:`~pipeline.samplers.tmms.sample_tmms`
    with the paper's defaults (``lights.stats`` says what each stage made)."""
    return sample_tmms(batch, n, seed=seed, params=params)


register(
    "tmms_paper",
    sample_tmms_paper,
    TmmsPaperParams,
    rank=2,
    description="tmms as the paper states it: over-segmenting mean-shift (h_r 0.03), Algorithm 2 merges to N, "
    "light at the stratum's centre",
    reference="Feng et al., Tone-Mapped Mean-shift Based Environment Map Sampling, IEEE TVCG 2016, Section 3",
)
