"""The first exact GT of a view reports its progress, and the pixels do not change for it."""

import torch

from pipeline.core.synthetic import studio
from renderers import visibility_store
from renderers.ground_truth import ground_truth_entry


def test_progress_counts_points_and_rays_and_changes_no_pixel():
    env = studio(16)  # 32x16: 512 lights
    kw = dict(width=12, height=12, cache=False)
    visibility_store.forget()  # every call below casts the view's shadow rays afresh
    plain, plain_mask, plain_stats = ground_truth_entry("girl", env, "full", **kw)
    visibility_store.forget()
    calls = []
    image, mask, stats = ground_truth_entry("girl", env, "full", progress=lambda *a: calls.append(a), **kw)
    visibility_store.forget()
    assert torch.equal(image, plain) and torch.equal(mask, plain_mask)
    done, total, rays = zip(*calls)
    assert list(done) == sorted(done) and done[-1] == total[0] == int(mask.sum()) and len(calls) > 1
    assert list(rays) == sorted(rays) and rays[-1] == stats.exact.rays == plain_stats.exact.rays > 0
