"""The lighting reference is computed once per map content and query, never reused for another map."""

from __future__ import annotations

import torch

import pipeline.lighting_error as le
from pipeline.core.synthetic import sky_with_sun
from pipeline.metrics import lighting_reference


def test_the_reference_is_kept_by_content_and_query(monkeypatch):
    calls = []
    compute = le._reference
    monkeypatch.setattr(le, "_reference", lambda *a: calls.append(1) or compute(*a))
    le._REFERENCES.clear()  # start from none kept
    x = sky_with_sun(16)
    first = lighting_reference(x, normals=32)
    first += 1.0  # the caller's copy: the kept one is not touched
    again = lighting_reference(x.clone(), normals=32)  # same content, another tensor
    assert len(calls) == 1 and torch.equal(again, compute(x, 32, le.DEFAULT_LOBES, None))
    y = x.clone()
    y[0, 3, 3] += 1.0  # one pixel changed: another map
    changed = lighting_reference(y, normals=32)
    assert len(calls) == 2 and not torch.equal(changed, again)
    lighting_reference(x, normals=33)  # another query
    lighting_reference(x.double(), normals=32)  # another dtype
    assert len(calls) == 4
