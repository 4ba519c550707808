"""pipeline/experiments/temporal.py: unchanged frames and flicker from what the run remembers."""

import torch

from pipeline.experiments.result_folder import ResultFolder
from pipeline.experiments.spec import Frame
from pipeline.experiments.temporal import FrameHistory
from pipeline.experiments.units import FrameResult


def _frame(name, **overrides):
    return Frame(name, lambda: None, overrides=overrides)


def test_a_frame_repeats_the_previous_only_within_the_tolerance_and_when_loaded_just_before():
    history = FrameHistory(["a", "b", "c"], temporal=True, unchanged_tolerance=0.1)
    x = torch.ones(3, 4, 8)
    assert not history.loaded(_frame("a"), x)
    assert history.loaded(_frame("b"), x * 1.05)
    assert not history.loaded(_frame("c"), x * 2)
    assert not FrameHistory(["a", "b"], temporal=False, unchanged_tolerance=1.0).loaded(_frame("b"), x)
    sweep = FrameHistory(["a", "b"], temporal=True, unchanged_tolerance=1.0)
    sweep.loaded(_frame("a"), x)
    assert not sweep.loaded(_frame("b", view=2), x)  # a sweep cell with its own settings


def _result(name, methods, seed):
    g = torch.Generator().manual_seed(seed)
    renders = torch.rand(len(methods) * 2, 6, 5, 3, generator=g)
    flat = [(m, r) for m in methods for r in range(2)]
    return FrameResult(
        name,
        flat=flat,
        renders=renders,
        gt=torch.rand(6, 5, 3, generator=g),
        mask=torch.rand(6, 5, generator=g) > 0.3,
        npz=name.encode(),
    )


def test_flicker_from_memory_equals_flicker_from_the_stored_renders(tmp_path):
    import io

    import numpy as np

    methods = ["m1", "m2"]
    folder = ResultFolder(tmp_path)
    folder.create({})
    first, second = _result("a", methods, 0), _result("b", methods, 1)
    firsts = [first.flat.index((m, 0)) for m in methods]
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        methods=np.array(methods),
        renders=first.renders[firsts].numpy(),
        gt=first.gt.numpy(),
        mask=first.mask.numpy(),
    )
    folder.write_renders("a", buffer.getvalue())

    remembered = FrameHistory(["a", "b"], temporal=True, unchanged_tolerance=0.0)
    remembered.committed(first, methods)
    resumed = FrameHistory(["a", "b"], temporal=True, unchanged_tolerance=0.0)  # "a" done by an earlier run
    args = ("b", second.renders, second.gt, second.mask, second.flat, methods, folder)
    from_memory, from_disk = remembered.flicker(*args), resumed.flicker(*args)
    assert from_memory.shape == (4,) and torch.equal(from_memory, from_disk)
    assert remembered.flicker("a", *args[1:]) is None  # the first frame has no previous
    assert remembered.renders_npz("a", folder) == b"a"
    remembered.reused("c", "a")
    assert remembered.renders_npz("c", folder) == b"a"
