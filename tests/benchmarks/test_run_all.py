"""benchmarks/run_all.py: its table and the README block it rewrites (no benchmark is run)."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _row(name, device="cpu", wall=12.5):
    return dict(
        benchmark=name,
        device=device,
        args="",
        wall_s=wall,
        cpu_s=20.0,
        load_before=1.0,
        load_after=2.0,
        status=0,
        headline="median total 0.5 s | max",
        what="w",
    )


def test_table_says_the_gpu_was_not_measured_without_cuda():
    block = _run_all().table([_row("tmms")], quick=True, cuda=False)
    assert "GPU: not measured (no CUDA device)" in block
    assert "GPU wall s" not in block
    row = [line for line in block.splitlines() if line.startswith("| tmms")][0]
    assert "| 12.5 | 20.0 | 1.0 → 2.0 | 0 |" in row and "median total 0.5 s / max" in row  # no stray column


def test_table_has_a_gpu_column_with_cuda():
    run_all = _run_all()
    block = run_all.table([_row("render"), _row("render", "cuda", 3.25), _row("tmms")], quick=False, cuda=True)
    assert "| GPU wall s |" in block
    rows = [line for line in block.splitlines() if line.startswith("| render") or line.startswith("| tmms")]
    assert len(rows) == 2 and "| 3.2 |" in rows[0] and "n/a (CPU only)" in rows[1]


def test_readme_block_rewritten_in_place(tmp_path):
    run_all = _run_all()
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{run_all.BEGIN}\nold table\n{run_all.END}\nafter\n")
    run_all.rewrite_readme(readme, "new table\n")
    assert readme.read_text() == f"# x\n\nbefore\n{run_all.BEGIN}\nnew table\n{run_all.END}\nafter\n"
