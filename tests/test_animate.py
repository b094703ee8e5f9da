"""`caterpillar animate`: a recording drawn over time to GIF (Pillow) and MP4 (ffmpeg)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXE = os.path.join(os.path.dirname(sys.executable), "caterpillar")
BAG = Path(__file__).resolve().parents[1] / "bags" / "reference_model_ii.mcap"


def animate(*args, timeout=240):
    return subprocess.run([EXE, "animate", str(BAG), *args], capture_output=True, text=True, timeout=timeout)


def test_a_gif_of_one_second_has_a_frame_per_fifth_of_a_second_and_shows_the_body(tmp_path):
    from PIL import Image

    out = animate("--out", str(tmp_path / "crawl.gif"), "--start", "8", "--end", "9", "--fps", "5", "--dpi", "40")
    assert out.returncode == 0, out.stderr
    im = Image.open(tmp_path / "crawl.gif")
    assert im.n_frames == 6  # t = 8.0, 8.2, ..., 9.0 at 5 frames per simulated second (speed 1)
    frames = []
    for i in range(im.n_frames):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB"), dtype=int))
    red = [((f[..., 0] > 180) & (f[..., 1] < 80) & (f[..., 2] < 80)).sum() for f in frames]  # gripping legs
    green = [((f[..., 1] > 110) & (f[..., 0] < 80) & (f[..., 2] < 80)).sum() for f in frames]  # masses
    assert all(g > 0 for g in green) and any(r > 0 for r in red), (red, green)
    assert any(np.abs(frames[0] - f).sum() > 0 for f in frames[1:])  # it moves


def test_an_mp4_is_encoded_by_ffmpeg(tmp_path):
    import imageio_ffmpeg

    path = tmp_path / "crawl.mp4"
    out = animate("--out", str(path), "--start", "8", "--end", "9", "--fps", "4", "--dpi", "40")
    assert out.returncode == 0, out.stderr
    data = path.read_bytes()
    assert data[4:8] == b"ftyp"
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(path), "-f", "null", "-"],
                           capture_output=True, text=True, timeout=60)
    import re

    frames = re.findall(r"frame=\s*(\d+)", probe.stderr)
    assert "Video: h264" in probe.stderr and frames and int(frames[-1]) == 5, probe.stderr[-1500:]  # 1 s at 4 fps


@pytest.mark.parametrize("args,needle", [
    (["--out", "crawl.avi"], "crawl.avi"), (["--out", "x.gif", "--fps", "0"], "--fps 0"),
    (["--out", "x.gif", "--start", "50"], "--start 50"), (["--out", "x.gif", "--speed", "-1"], "--speed -1")])
def test_bad_animation_options_are_one_line_errors(args, needle, tmp_path):
    out = subprocess.run([EXE, "animate", str(BAG), *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("caterpillar animate: error:"), out.stderr
    assert not list(tmp_path.iterdir())
