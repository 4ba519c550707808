"""``envstrata score``: a rendering against a GT image or the exact GT of a scene, with the metric table's
functions; checked on answers known in closed form, and on a Mitsuba render of our ``.xml`` export."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from cli.main import main
from pipeline.core import hdr_io


def _score(capsys, *argv: str) -> tuple[int, dict | str, str]:
    code = main(["score", *argv])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if "--json" in argv and code == 0 else out), err


@pytest.fixture
def image(tmp_path):
    x = torch.rand(3, 24, 20, generator=torch.Generator().manual_seed(0)) + 0.1
    hdr_io.save(tmp_path / "a.exr", x)
    return x, tmp_path / "a.exr"


def test_an_image_against_itself_scores_perfectly(capsys, image):
    _, path = image
    code, result, _ = _score(capsys, str(path), "--against", str(path), "--json", "--no-jod")
    assert code == 0
    s = result["scores"]
    assert s["rmse"] == 0.0 and s["rel_rmse"] == 0.0 and s["ssim"] == 1.0 and s["ssim_paper"] == 1.0
    assert s["jod"] is None and result["notes"] == {"jod": "--no-jod"} and result["mask_pixels"] == 24 * 20


def test_a_scaled_copy_has_the_analytic_relative_rmse(capsys, image, tmp_path):
    """R = s·G: RMSE = |s − 1|·sqrt(mean G²) and relative RMSE = that / mean G, over the mask's pixels."""
    x, path = image
    scale = 1.25
    hdr_io.save(tmp_path / "scaled.exr", x * scale)
    mask = torch.zeros(3, 24, 20)
    mask[:, 5:17, 3:11] = 1.0
    hdr_io.save(tmp_path / "mask.exr", mask)
    code, result, err = _score(
        capsys, str(tmp_path / "scaled.exr"), "--against", str(path), "--mask", str(tmp_path / "mask.exr"), "--json"
    )
    assert code == 0 and result["mask"].startswith("the pixels > 0 of")
    g = x[:, 5:17, 3:11].double().numpy()
    rmse = (scale - 1) * math.sqrt((g**2).mean())
    assert result["mask_pixels"] == 12 * 8
    assert result["scores"]["rmse"] == pytest.approx(rmse, rel=1e-6)
    assert result["scores"]["rel_rmse"] == pytest.approx(rmse / g.mean(), rel=1e-6)
    assert result["scores"]["ssim"] < 1.0
    try:
        import pycvvdp  # noqa: F401
    except ImportError:
        assert result["scores"]["jod"] is None and "cvvdp" in result["notes"]["jod"]
    else:
        assert 0 < result["scores"]["jod"] < 10.0


def test_the_table_goes_to_stdout_one_metric_a_line(capsys, image):
    _, path = image
    code, out, err = _score(capsys, str(path), "--against", str(path), "--no-jod")
    assert code == 0
    lines = out.splitlines()
    assert [line.split("  ")[0].strip() for line in lines] == [
        "SSIM",
        "SSIM (Wang 2004 on the 8-bit frame)",
        "RMSE (radiance)",
        "relative RMSE",
        "JOD (ColorVideoVDP)",
    ]
    assert lines[-1].endswith("n/a (--no-jod)") and lines[2].endswith("  0")
    assert "against" not in out


def test_bad_inputs_are_one_error_line_and_exit_2(capsys, image, tmp_path):
    x, path = image
    hdr_io.save(tmp_path / "small.exr", x[:, :12])
    nan = x.clone()
    nan[0, 3, 4] = float("nan")
    hdr_io.save(tmp_path / "nan.exr", nan)
    cases = [
        ((str(tmp_path / "small.exr"), "--against", str(path)), "small.exr is 20x12, its ground truth 20x24"),
        ((str(tmp_path / "nan.exr"), "--against", str(path)), "nan.exr: 1 non-finite"),
        ((str(tmp_path / "missing.exr"), "--against", str(path)), "missing.exr"),
        ((str(path), "--scene", "ball"), "--scene needs --envmap"),
        ((str(path), "--against", str(path), "--view", "2"), "--view go(es) with --scene"),
    ]
    for argv, message in cases:
        code, _, err = _score(capsys, *argv, "--no-jod")
        errors = [line for line in err.splitlines() if line.startswith("envstrata: error:")]
        assert code == 2 and len(errors) == 1 and message in errors[0], (argv, err)


def test_our_ground_truth_scored_against_the_scene_is_exact(capsys, tmp_path):
    """``render --ground-truth`` and ``score --scene`` render the same GT: RMSE 0, SSIM 1, the scene's own mask."""
    gt = tmp_path / "gt.exr"
    common = ["--gt-resolution", "full", "--cache-dir", str(tmp_path / "cache")]
    size = ["--width", "16", "--height", "16"]
    assert (
        main(["render", "--scene", "ball", "--ground-truth", "synthetic:sky:8", "--out", str(gt), *size, *common]) == 0
    )
    capsys.readouterr()
    code, result, err = _score(
        capsys, str(gt), "--scene", "ball", "--envmap", "synthetic:sky:8", "--json", "--no-jod", *common
    )
    assert code == 0 and result["mask"] == "ball's own pixels"
    assert result["scores"]["rmse"] == 0.0 and result["scores"]["ssim"] == 1.0
    assert 0 < result["mask_pixels"] < 16 * 16


def test_a_mitsuba_render_of_our_xml_scores_close_to_the_exact_ground_truth(capsys, tmp_path):
    """The README's example: lights exported to .xml, the ball rendered by Mitsuba 3 (plain diffuse BSDF,
    no ambient), scored against our exact GT without the ambient term, over the ball's interior (at the
    silhouette Mitsuba's box filter mixes in its black background; ours shoots a ray per pixel centre)."""
    mi = pytest.importorskip("mitsuba", reason="needs Mitsuba 3 (the validate extra)")
    import renderers
    from docs.mitsuba_scene import interior_mask, write_scene
    from pipeline.core.light_files import read_lights

    mi.set_variant("scalar_rgb")
    out = str(tmp_path / "l.xml")
    assert main(["sample", "synthetic:sky:16", "-n", "8", "--method", "median_cut", "--out", out]) == 0
    w = 24
    write_scene(tmp_path, "ball", "l.xml", w, w, 512)
    mask = interior_mask("ball", w, w)
    hdr_io.save(tmp_path / "interior.exr", torch.from_numpy(mask).float().expand(3, w, w))
    image = np.array(mi.render(mi.load_file(str(tmp_path / "scene.xml")), seed=0), dtype=np.float32)
    hdr_io.save(tmp_path / "mitsuba.exr", torch.from_numpy(image).permute(2, 0, 1))
    capsys.readouterr()
    argv = [str(tmp_path / "mitsuba.exr"), "--scene", "ball", "--envmap", "synthetic:sky:16", "--mask"]
    argv += [str(tmp_path / "interior.exr"), "--no-ambient"]
    cache = str(tmp_path / "cache")
    code, result, _ = _score(capsys, *argv, "--json", "--no-jod", "--cache-dir", cache)
    assert code == 0
    # Our own render of the same lights with the same plain diffuse material, scored the same way: Mitsuba's
    # score differs from it by Mitsuba's noise only (512 spp, one of the 8 lights sampled per path).
    ours = renderers.render("ball", read_lights(out), w, w, material=renderers.Material(ka=0.0, kd=0.5))[0]
    hdr_io.save(tmp_path / "ours.exr", ours.permute(2, 0, 1))
    code, mine, _ = _score(capsys, str(tmp_path / "ours.exr"), *argv[1:], "--json", "--no-jod", "--cache-dir", cache)
    assert code == 0 and 0 < mine["scores"]["rel_rmse"] < 0.2
    assert abs(result["scores"]["rel_rmse"] - mine["scores"]["rel_rmse"]) < 0.05
    assert result["scores"]["ssim"] > 0.9
    # With the ambient term the GT is brighter than any plain diffuse render.
    code, with_ambient, _ = _score(capsys, *argv[:-1], "--json", "--no-jod", "--cache-dir", cache)
    assert with_ambient["scores"]["rel_rmse"] > result["scores"]["rel_rmse"]
    print("\nscore, interior of the ball under 8 median-cut lights: Mitsuba", result["scores"], "ours", mine["scores"])
