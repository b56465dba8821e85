"""Start-up cost: ``ninet --help`` and one-line argument errors come back without importing torch."""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

import pytest

HEAVY = ("torch", "cv2", "open3d", "numpy")
COMMANDS = ["ablate", "bench", "data", "demo", "eval", "export", "finetune", "infer", "info", "main",
            "pointcloud", "pseudo_normals", "synth", "train", "variants"]  # fmt: skip


def _loaded_after(statement: str) -> list[str]:
    probe = f"import sys\n{statement}\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()


@pytest.mark.parametrize("module", COMMANDS)
def test_cli_modules_import_no_heavy_library(module):
    assert _loaded_after(f"import ninet_cli.{module}") == []


def test_package_root_is_lazy():
    assert _loaded_after("import ninet, ninet.errors; ninet.__version__") == []
    assert "torch" in _loaded_after("import ninet; ninet.load_checkpoint")  # the lazy name really loads it


def _run(*args: str) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "ninet_cli.main", *args], capture_output=True, text=True)
    return time.perf_counter() - start, done


@pytest.mark.parametrize(
    "args, code",
    [
        (["--help"], 0),
        (["infer", "left.png", "right.png", "--precision", "fp8"], 2),
        (["infer", "left.png", "right.png", "--device", "tpu"], 2),
        (["data", "check", "synth", "--samples", "-3"], 2),
    ],
)
def test_help_and_argument_errors_are_fast(args, code):
    """The issue's bar: under 0.5 s; asserted with a generous margin (median of 5 runs under 1.0 s)."""
    runs = [_run(*args) for _ in range(5)]
    assert all(done.returncode == code for _, done in runs), runs[0][1].stderr
    if code == 2:
        assert len(runs[0][1].stderr.strip().splitlines()) == 1, runs[0][1].stderr
    assert statistics.median(seconds for seconds, _ in runs) < 1.0
