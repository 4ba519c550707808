"""pipeline/hdr_io.py: round trips through every format, sequences, and each clear error."""

import os

import numpy as np
import OpenImageIO as oiio
import pytest
import torch

from pipeline.core import hdr_io, sequences
from pipeline.core.errors import EnvstrataError, InputFileError, SequenceError
from pipeline.core.synthetic import sky_with_sun


@pytest.fixture
def sky():
    return sky_with_sun(16)


@pytest.mark.parametrize("suffix, tol", [(".exr", 0.0), (".pfm", 0.0), (".tif", 0.0), (".hdr", 1.0 / 128)])
def test_round_trip(tmp_path, sky, suffix, tol):
    path = tmp_path / f"map{suffix}"
    hdr_io.save(path, sky)
    back = hdr_io.load(path)
    assert back.shape == sky.shape and back.dtype == torch.float32
    # RGBE keeps 8 mantissa bits per pixel: relative error ≤ 2^-7 of the pixel's largest channel.
    assert torch.all((back - sky).abs() <= tol * sky.amax(dim=0, keepdim=True) + 1e-12)


def test_half_exr_round_trip(tmp_path, sky):
    hdr_io.save(tmp_path / "h.exr", sky, half=True)
    assert torch.allclose(hdr_io.load(tmp_path / "h.exr"), sky.half().float())


def test_exr_is_read_with_openexr_independently_of_oiio(tmp_path, sky):
    hdr_io.save(tmp_path / "a.exr", sky)
    pixels = oiio.ImageInput.open(str(tmp_path / "a.exr")).read_image("float")
    assert np.array_equal(pixels, sky.permute(1, 2, 0).numpy())


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="no such file"):
        hdr_io.load(tmp_path / "nope.exr")


def test_truncated_files(tmp_path, sky):
    for suffix in (".exr", ".hdr"):
        good = tmp_path / f"good{suffix}"
        hdr_io.save(good, sky)
        bad = tmp_path / f"bad{suffix}"
        bad.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
        with pytest.raises(InputFileError, match=str(bad.name)):
            hdr_io.load(bad)


def test_png_renamed_exr(tmp_path, sky):
    png = tmp_path / "x.png"
    hdr_io.save(png, sky.clamp(0, 1))
    fake = tmp_path / "x.exr"
    fake.write_bytes(png.read_bytes())
    with pytest.raises(InputFileError, match="not a readable OpenEXR file"):
        hdr_io.load(fake)


def test_fewer_than_three_channels(tmp_path):
    out = oiio.ImageOutput.create(str(tmp_path / "grey.tif"))
    out.open(str(tmp_path / "grey.tif"), oiio.ImageSpec(8, 4, 1, "float"))
    out.write_image(np.ones((4, 8, 1), np.float32))
    out.close()
    with pytest.raises(InputFileError, match="3 colour channels, found 1"):
        hdr_io.load(tmp_path / "grey.tif")


def test_not_two_to_one_names_the_size(tmp_path):
    hdr_io.save(tmp_path / "sq.exr", torch.ones(3, 8, 8))
    with pytest.raises(InputFileError, match="8x8"):
        hdr_io.load(tmp_path / "sq.exr")


def test_non_finite_pixels_are_an_error_unless_sanitized(tmp_path, sky, caplog):
    x = sky.clone()
    x[0, 1, 1] = float("nan")
    x[1, 2, 2] = float("inf")
    x[2, 3, 3] = -5.0
    hdr_io.save(tmp_path / "bad.exr", x)
    with pytest.raises(InputFileError, match="2 non-finite and 1 negative"):
        hdr_io.load(tmp_path / "bad.exr")
    loaded = hdr_io.read_map(tmp_path / "bad.exr", sanitize=True)
    assert loaded.sanitized_pixels == 3
    assert torch.isfinite(loaded.radiance).all() and loaded.radiance.min() >= 0
    assert loaded.radiance[0, 1, 1] == 0 and loaded.radiance[2, 3, 3] == 0
    assert "3 pixel(s)" in caplog.text


def test_unreadable_permissions(tmp_path, sky):
    if os.geteuid() == 0:
        pytest.skip("root reads every file; permission errors cannot be provoked")
    hdr_io.save(tmp_path / "p.exr", sky)
    os.chmod(tmp_path / "p.exr", 0)
    with pytest.raises(InputFileError, match="permission denied"):
        hdr_io.load(tmp_path / "p.exr")


def _write_frames(folder, count, height=8):
    folder.mkdir(exist_ok=True)
    for k in range(count):
        hdr_io.save(folder / f"frame_{k:04d}.exr", torch.full((3, height, 2 * height), float(k)))


def test_sequence_by_folder_glob_and_printf_in_numeric_order(tmp_path):
    _write_frames(tmp_path / "seq", 12)
    expected = [f"frame_{k:04d}" for k in range(12)]
    for spec in (tmp_path / "seq", f"{tmp_path}/seq/*.exr", f"{tmp_path}/seq/frame_%04d.exr"):
        frames = list(sequences.load_sequence(spec))
        assert [name for name, _ in frames] == expected
        assert [float(x[0, 0, 0]) for _, x in frames] == list(range(12))


def test_an_existing_file_or_folder_wins_over_a_glob_pattern(tmp_path):
    """``map[1].exr`` names that file, not the glob's match map1.exr; ``take[2]`` that folder (issue 24)."""
    for name, value in (("map[1].exr", 1.0), ("map1.exr", 2.0)):
        hdr_io.save(tmp_path / name, torch.full((3, 4, 8), value))
    assert sequences.sequence_files(tmp_path / "map[1].exr") == [tmp_path / "map[1].exr"]
    assert float(hdr_io.load(tmp_path / "map[1].exr")[0, 0, 0]) == 1.0
    _write_frames(tmp_path / "take[2]", 2)
    _write_frames(tmp_path / "take2", 3)
    assert [n for n, _ in sequences.load_sequence(tmp_path / "take[2]")] == ["frame_0000", "frame_0001"]
    # A pattern that names nothing as itself is still a pattern.
    assert sequences.sequence_files(f"{tmp_path}/map[1x].exr") == [tmp_path / "map1.exr"]


def test_a_printf_pattern_takes_its_width_exactly_and_logs_gaps(tmp_path, caplog):
    """%04d is frame_0003, not frame_3 or frame_00002 (one frame run twice); 3 → 5 → 9 is logged (issue 24)."""
    (tmp_path / "s").mkdir()
    for name in ("frame_0003", "frame_0005", "frame_0009", "frame_3", "frame_00002", "frame_12345"):
        hdr_io.save(tmp_path / "s" / f"{name}.exr", torch.zeros((3, 4, 8)))
    with caplog.at_level("WARNING", logger="envstrata"):
        files = sequences.sequence_files(f"{tmp_path}/s/frame_%04d.exr")
    assert [p.stem for p in files] == ["frame_0003", "frame_0005", "frame_0009", "frame_12345"]
    assert "3 → 5, 5 → 9, 9 → 12345" in caplog.text
    caplog.clear()
    assert [p.stem for p in sequences.sequence_files(f"{tmp_path}/s/frame_%d.exr")] == ["frame_3", "frame_12345"]
    assert [p.stem for p in sequences.sequence_files(f"{tmp_path}/s/frame_%05d.exr")] == ["frame_00002", "frame_12345"]


def test_natural_sort_without_zero_padding(tmp_path):
    (tmp_path / "s").mkdir()
    for k in (1, 2, 10):
        hdr_io.save(tmp_path / "s" / f"f{k}.exr", torch.full((3, 4, 8), float(k)))
    assert [n for n, _ in sequences.load_sequence(f"{tmp_path}/s/f%d.exr")] == ["f1", "f2", "f10"]
    assert [n for n, _ in sequences.load_sequence(tmp_path / "s")] == ["f1", "f2", "f10"]


def test_sequence_is_lazy(tmp_path):
    _write_frames(tmp_path / "seq", 3)
    (tmp_path / "seq" / "frame_0002.exr").write_bytes(b"garbage")
    frames = sequences.load_sequence(tmp_path / "seq")
    assert next(frames)[0] == "frame_0000"  # the broken third frame is not read yet
    assert next(frames)[0] == "frame_0001"
    with pytest.raises(InputFileError, match="frame_0002"):
        next(frames)


def test_empty_sequence(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SequenceError, match="no frames"):
        list(sequences.load_sequence(tmp_path / "empty"))
    with pytest.raises(SequenceError, match="no frames"):
        list(sequences.load_sequence(f"{tmp_path}/empty/*.exr"))


def test_frames_of_different_sizes(tmp_path):
    _write_frames(tmp_path / "seq", 2)
    hdr_io.save(tmp_path / "seq" / "frame_0002.exr", torch.ones(3, 4, 8))
    with pytest.raises(SequenceError, match="frame_0002.exr: frame is 8x4 but the sequence"):
        list(sequences.load_sequence(tmp_path / "seq"))


def test_writing_into_a_missing_folder_is_a_clear_error(tmp_path, sky):
    with pytest.raises(EnvstrataError, match="does not exist"):
        hdr_io.save(tmp_path / "missing" / "x.exr", sky)


def test_png_is_written_as_8_bit_display_image(tmp_path):
    ramp = torch.linspace(0, 1, 16).expand(3, 8, 16).contiguous()
    hdr_io.save(tmp_path / "r.png", ramp)
    image = oiio.ImageInput.open(str(tmp_path / "r.png"))
    assert image.spec().format == oiio.UINT8
    pixels = image.read_image("uint8")
    assert pixels[0, 0, 0] == 0 and pixels[0, -1, 0] == 255
    assert not list(tmp_path.glob(".*"))  # no temp files left behind


def test_pfm_rows_follow_the_format_bottom_up(tmp_path):
    """A PFM written by hand (rows bottom-to-top, as the format defines) reads top row first."""
    image = np.zeros((4, 8, 3), np.float32)
    image[0] = 1.0  # the top row is bright
    with open(tmp_path / "m.pfm", "wb") as fh:
        fh.write(b"PF\n8 4\n-1.0\n")
        fh.write(image[::-1].astype("<f4").tobytes())
    x = hdr_io.load(tmp_path / "m.pfm")
    assert float(x[0, 0].min()) == 1.0 and float(x[0, 1:].max()) == 0.0


def test_written_files_are_ordinary_readable_files(tmp_path, sky):
    hdr_io.save(tmp_path / "m.exr", sky)
    mode = (tmp_path / "m.exr").stat().st_mode & 0o777
    assert mode == 0o666 & ~_current_umask()


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# --------------------------------------------------------------------------- layers, parts, headers (issue 17)


@pytest.fixture(scope="module")
def layered(tmp_path_factory):
    from tests.stress.corpus import write_layered_exrs

    return write_layered_exrs(tmp_path_factory.mktemp("layered"))


def _as_map(pixels: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(pixels)


def test_top_level_rgb_is_read_beside_another_layer(layered):
    path, layers = layered["top_and_layer"]
    assert torch.equal(hdr_io.load(path), _as_map(layers[""]))
    assert torch.equal(hdr_io.load(path, layer="specular"), _as_map(layers["specular"]))


def test_the_only_rgb_layer_is_read(layered):
    path, layers = layered["one_layer"]
    assert torch.equal(hdr_io.load(path), _as_map(layers["beauty"]))


def test_two_layers_without_top_level_rgb_are_refused_naming_them(layered):
    path, layers = layered["two_layers"]
    with pytest.raises(InputFileError, match=r"2 layers hold RGB \(beauty, specular\); pick one with --layer"):
        hdr_io.load(path)
    assert torch.equal(hdr_io.load(path, layer="beauty"), _as_map(layers["beauty"]))
    assert torch.equal(hdr_io.load(path, layer="specular"), _as_map(layers["specular"]))
    with pytest.raises(InputFileError, match="no layer 'diffuse'.*layers with RGB: beauty, specular"):
        hdr_io.load(path, layer="diffuse")


def test_channels_of_different_layers_are_never_mixed(layered):
    path, _ = layered["mixed"]  # depth.R with top-level G and B
    with pytest.raises(InputFileError, match="needs R, G and B channels, found 3 channel\\(s\\): B, G, depth.R"):
        hdr_io.load(path)


def test_rgb_in_a_later_part_is_named(layered):
    path, _ = layered["rgb_in_part_1"]
    with pytest.raises(InputFileError, match=r"part 0 has no R, G, B channels but part 1 \('beauty'\) has"):
        hdr_io.load(path)


def test_a_deep_exr_is_a_clear_error(layered):
    with pytest.raises(InputFileError, match="a deep OpenEXR file"):
        hdr_io.load(layered["deep"][0])


def test_a_huge_header_is_refused_before_any_pixel_is_allocated(layered, monkeypatch):
    path, _ = layered["huge_header"]
    assert path.stat().st_size < 25_000
    assert hdr_io.image_size(path) == (65536, 32768)
    opened = []
    real = hdr_io.OpenEXR.File

    def spy(*args, **kwargs):
        opened.append(kwargs.get("header_only", False))
        return real(*args, **kwargs)

    monkeypatch.setattr(hdr_io.OpenEXR, "File", spy)
    with pytest.raises(InputFileError, match="claims 65536x32768 pixels, over the limit"):
        hdr_io.load(path)
    assert opened == [True]  # only the header was read
    small = path.with_name("small.exr")
    hdr_io.save(small, torch.ones(3, 8, 16))
    with pytest.raises(InputFileError, match="claims 16x8 pixels, over the limit of 100 pixels"):
        hdr_io.read_map(small, max_pixels=100)


def test_a_huge_header_of_another_format_is_refused_too(tmp_path):
    out = oiio.ImageOutput.create("big.tif")
    spec = oiio.ImageSpec(40, 20, 3, "float")
    assert out.open(str(tmp_path / "big.tif"), spec) and out.write_image(np.ones((20, 40, 3), np.float32))
    out.close()
    with pytest.raises(InputFileError, match="claims 40x20 pixels, over the limit of 799 pixels"):
        hdr_io.read_map(tmp_path / "big.tif", max_pixels=799)


def test_8_bit_input_is_linearised_from_srgb_with_a_warning(tmp_path, caplog):
    hdr_io.save(tmp_path / "ldr.png", torch.full((3, 8, 16), 0.5))
    stored = 128 / 255  # what 0.5 became in 8 bits
    expected = ((stored + 0.055) / 1.055) ** 2.4  # the sRGB curve, IEC 61966-2-1
    with caplog.at_level("WARNING", logger="envstrata"):
        x = hdr_io.load(tmp_path / "ldr.png")
    assert torch.allclose(x, torch.full_like(x, expected), rtol=1e-6)
    assert "uint8 image holds display values, not radiance" in caplog.text


def test_integer_exr_warns(tmp_path, caplog):
    import OpenEXR

    z = np.full((8, 16), 7, np.uint32)
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"R": z, "G": z, "B": z}).write(str(tmp_path / "uint.exr"))
    with caplog.at_level("WARNING", logger="envstrata"):
        assert float(hdr_io.load(tmp_path / "uint.exr").max()) == 7.0
    assert "integer (UINT) colour channels" in caplog.text


def test_a_symlink_loop_is_named_as_such(tmp_path):
    (tmp_path / "a.exr").symlink_to(tmp_path / "b.exr")
    (tmp_path / "b.exr").symlink_to(tmp_path / "a.exr")
    with pytest.raises(InputFileError, match="a.exr: a symbolic link loop"):
        hdr_io.load(tmp_path / "a.exr")
    (tmp_path / "c.exr").symlink_to(tmp_path / "gone.exr")
    with pytest.raises(InputFileError, match="c.exr: a symbolic link to a missing file"):
        hdr_io.load(tmp_path / "c.exr")


def test_load_takes_a_manifest_name_as_the_cli_does(monkeypatch, tmp_path):
    from pipeline.core import data
    from pipeline.core.errors import DataError

    monkeypatch.delenv(data.ENV_VAR, raising=False)
    monkeypatch.chdir(tmp_path)  # no file called "grace" here
    with pytest.raises(DataError, match=f"grace: set {data.ENV_VAR}"):
        hdr_io.load("grace")
    with pytest.raises(InputFileError, match="no such file"):
        hdr_io.load("not_a_map_name")
