"""``envstrata bench``: the time/error table and the Pareto figure, at a tiny size."""

from cli.main import main


def test_bench_prints_table_and_writes_pareto_plot(tmp_path, capsys):
    code = main(
        [
            "bench",
            "synthetic:sky:16",
            "--n",
            "4,8",
            "--methods",
            "median_cut,mcis",
            "--scene",
            "ball",
            "--width",
            "16",
            "--height",
            "16",
            "--gt-resolution",
            "16x8",
            "--no-jod",
            "--no-progress",
            "--cache-dir",
            str(tmp_path / "gt"),
            "--out",
            str(tmp_path / "b"),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "machine:" in out and "rel RMSE" in out
    table = [line.split() for line in out.splitlines() if line.startswith(("median_cut", "mcis"))]
    assert sorted((row[0], row[1]) for row in table) == [
        ("mcis", "4"),
        ("mcis", "8"),
        ("median_cut", "4"),
        ("median_cut", "8"),
    ]
    assert 'alt="error against sampling time"' in (tmp_path / "b" / "report.html").read_text()


def test_every_method_warms_up_before_the_first_timed_unit(tmp_path, monkeypatch):
    import pipeline.experiments.bench
    import pipeline.experiments.units

    calls = []

    def recorder(kind, real):
        def sample(batch, n, method="tmms", **kwargs):
            calls.append((kind, method))
            return real(batch, n, method=method, **kwargs)

        return sample

    bench, units = pipeline.experiments.bench, pipeline.experiments.units
    monkeypatch.setattr(bench, "WARMED", set())  # as in a fresh process (an earlier test may have warmed up)
    monkeypatch.setattr(bench, "sample", recorder("warm-up", bench.sample))
    monkeypatch.setattr(units, "sample", recorder("unit", units.sample))
    assert (
        main(
            [
                "bench",
                "synthetic:sky:16",
                "-n",
                "4,8",
                "--methods",
                "median_cut,mcis",
                "--scene",
                "ball",
                "--width",
                "8",
                "--height",
                "8",
                "--gt-resolution",
                "16x8",
                "--no-jod",
                "--no-progress",
                "--cache-dir",
                str(tmp_path / "gt"),
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    assert calls[:2] == [("warm-up", "median_cut"), ("warm-up", "mcis")]
    assert [c for c in calls[2:] if c[0] == "warm-up"] == [] and len(calls) > 2


def test_an_unknown_method_fails_before_any_map_is_loaded(tmp_path, capsys):
    code = main(
        [
            "bench",
            str(tmp_path / "missing.exr"),
            "-n",
            "4",
            "--methods",
            "median_cut,nosuch",
            "--out",
            str(tmp_path / "b"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "nosuch" in err and "missing.exr" not in err
    assert not (tmp_path / "b").exists()


def test_bench_scores_every_row_with_the_exact_lighting_error(tmp_path, capsys):
    import csv

    from pipeline.core import lights as lights_io
    from pipeline.core.synthetic import sky_with_sun
    from pipeline.metrics import lighting_error

    assert (
        main(
            [
                "bench",
                "synthetic:sky:16",
                "-n",
                "4,8",
                "--methods",
                "median_cut,mcis",
                "--scene",
                "ball",
                "--width",
                "8",
                "--height",
                "8",
                "--gt-resolution",
                "16x8",
                "--no-jod",
                "--no-progress",
                "--cache-dir",
                str(tmp_path / "gt"),
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 0
    )
    assert "light diff" in capsys.readouterr().out
    rows = list(csv.DictReader(open(tmp_path / "b" / "metrics.csv")))
    means = {}
    for row in rows:
        means.setdefault(row["method"], []).append(float(row["lighting_diffuse"]))
        assert float(row["lighting_cos20"]) > 0
    # 8 lights beat 4 for the stratifying median cut; one draw of mcis (random) need not
    assert means["median_cut"][1] < means["median_cut"][0] and all(e > 0 for e in means["mcis"])
    # the column is lighting_error of the stored lights against the full-resolution map
    row = next(r for r in rows if r["method"] == "median_cut")
    stored = lights_io.LightSet.from_json(tmp_path / "b" / "lights" / "median_cut" / f"{row['frame']}.json")
    ours = lighting_error(stored, sky_with_sun(16), lobes=(1,))[1]
    assert abs(ours - float(row["lighting_diffuse"])) <= 1e-5 * ours
    assert 'alt="error against sampling time"' in (tmp_path / "b" / "report.html").read_text()


def test_a_unit_that_fails_is_an_error_after_the_others_are_kept(tmp_path, capsys):
    # 300 lights from a 16x8 map (128 pixels) cannot be sampled: that unit fails, the N = 4 one is kept.
    argv = ["bench", "synthetic:sky:8", "--n", "4,300", "--methods", "median_cut", "--scene", "ball"]
    argv += ["--width", "8", "--height", "8", "--gt-resolution", "full", "--no-jod", "--no-progress"]
    assert main([*argv, "--cache-dir", str(tmp_path / "gt"), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "envstrata: error: 1 of 2 unit(s) could not be processed (first: sky__n0300)" in err, err
    assert (tmp_path / "b" / "metrics.csv").read_text().count("median_cut") == 1
