"""python -m jaxpbr render: files written, progress, one-line errors."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest

from jaxpbr import cli, tonemap
from jaxpbr import io as jio

# Tiny settings: the command's cost here is compilation, not pixels. No IBL (its
# prefilter is one more program to compile; IBL renders are tested in
# tests/raster and by `make demo`).
FAST = ["--size", "32x24", "--env", "none", "--shadow-size", "64"]


@pytest.fixture(autouse=True)
def _no_default_cache(monkeypatch):
    # cli.main runs in the test process: without a cache directory given to JAX (the
    # Makefile gives one), the command would set the user's cache directory for the
    # rest of the session. tests/test_compilation.py tests the cache in subprocesses.
    monkeypatch.setenv("JAXPBR_COMPILATION_CACHE", "off")


def run(*args):
    out = io.StringIO()
    status = cli.main(["render", *args], stream=out)
    return status, out.getvalue()


def test_turntable_of_the_demo_scene_to_png_and_exr(tmp_path):
    status, log = run(*FAST, "--views", "3", "-o", str(tmp_path / "t.png"))
    assert status == 0, log
    paths = [tmp_path / f"t_{k:03d}.png" for k in range(3)]
    images = [jio.read_image(p) for p in paths]
    assert all(im.shape == (24, 32, 3) for im in images)
    # Different views of the scene give different pictures, each with content.
    assert not np.allclose(images[0], images[1])
    assert all(im.std() > 0.02 for im in images)
    assert "3/3 views" in log and "demo scene" in log
    # The same views as linear EXR (one compiled program serves both runs): tone
    # mapped, they are the PNGs, within a code of rounding (EXR stores halves).
    status, log = run(*FAST, "--views", "3", "-o", str(tmp_path / "t.exr"))
    assert status == 0, log
    hdr = jio.read_image(tmp_path / "t_000.exr")
    assert hdr.shape == (24, 32, 3) and hdr.max() > 0.05
    codes = np.asarray(tonemap.display(hdr, method="agx")) / 255.0
    np.testing.assert_allclose(codes, images[0], atol=1.5 / 255.0)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.glb"], "missing.glb"),
        (["--tonemap", "filmic"], "--tonemap must be one of"),
        (["-o", "out.jpg"], "--output must end in .png or .exr"),
        (["--views", "0"], "--views must be >= 1"),
        (["--env", "nowhere.hdr"], "--env"),
        (["--camera", "7"], "camera index 7 out of range"),
    ],
)
def test_errors_are_one_line(tmp_path, args, message):
    status, log = run(*args)
    assert status == 2
    lines = log.strip().splitlines()
    assert lines[-1].startswith("error: ") and message in lines[-1], log
    assert "Traceback" not in log


def test_bad_size_is_a_usage_error():
    result = subprocess.run(
        [sys.executable, "-m", "jaxpbr", "render", "--size", "big"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert "expected WIDTHxHEIGHT" in result.stderr
    assert "Traceback" not in result.stderr
