"""Importing the library and a first render print nothing: warp's CUDA-driver line of a CPU machine
is filtered for library users as for the CLI (pipeline.core.warp_runtime starts warp at import)."""

import os

import pytest

from tests.conftest import run_python

SCRIPT = """
import pipeline
import renderers
from pipeline.core.synthetic import studio
from pipeline.samplers import sample

lights = sample(studio(16), 8, method="median_cut")
image, mask = renderers.render("ball", lights, 16, 16)
print(tuple(image.shape), int(mask.sum()) > 0)
"""


@pytest.mark.slow  # over ~10 s on a loaded 2-core machine: not in make test-fast
def test_import_sample_and_render_print_nothing_on_stderr():
    proc = run_python(SCRIPT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "(1, 16, 16, 3) True"
    assert proc.stderr == ""


def test_other_native_output_still_reaches_stderr(capfd):
    from pipeline.core.quiet import KNOWN_NOISE, filtered_native_stderr

    with filtered_native_stderr(KNOWN_NOISE):
        os.write(2, (KNOWN_NOISE[0] + ". GPU execution will not be available.\n").encode())
        os.write(2, b"something else\n")
    assert capfd.readouterr().err == "something else\n"
