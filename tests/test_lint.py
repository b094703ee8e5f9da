"""Linters run as tests (as in ros2/demos): pyflakes errors and syntax errors, via ruff."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_no_errors():
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--select", "F,E9",
                          "--line-length", "120", "plant_sim", "segment_controller", "caterpillar_bringup",
                          "tests", "bench"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
