"""Animations of a run: `caterpillar animate BAG --out crawl.gif|crawl.mp4`, and the side-by-side
crawling-against-inching animation `reproduce` writes.

Each panel shows the body at the frame's time (masses, springs coloured by their segment's
phase, legs under the legged masses, red while they grip, the head as an arrow, the ground
with a tick every cm), and below it the phase of every oscillator over the shown interval
(fig. 5's raster, figures.phase_raster) with a cursor at the frame's time: the wave travelling
from tail to head. The grip criterion is figures.gripping, as `analyze --plot` and fig. 5 use it.

Encoding: matplotlib's animation writers; GIF with Pillow (a matplotlib dependency), MP4 with
ffmpeg, from the imageio-ffmpeg wheel (requirements.txt) or an ffmpeg on PATH.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from segment_controller.errors import CaterpillarError

from . import figures

FORMATS = (".gif", ".mp4")


class AnimateError(CaterpillarError, ValueError):
    """A bad animation request; the message names the option or file."""


@dataclass
class Series:
    """One body over time: t (T,), x (T, N) cm, theta (T, N-1), alpha (T, N), grip (T, N) bool, and for a
    body in its plane z (T, N) cm: each module's lowest point above the ground plane (None on the line)."""

    title: str
    t: np.ndarray
    x: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    grip: np.ndarray
    z: np.ndarray | None = None

    def window(self, start: float | None, end: float | None) -> "Series":
        """The samples from `start` to `end` seconds after the first (None: from the start, to the end);
        AnimateError if fewer than two."""
        t0 = self.t[0] + (start or 0.0)
        t1 = self.t[0] + end if end is not None else self.t[-1]
        keep = (self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9)
        if keep.sum() < 2:
            raise AnimateError(f"{self.title}: fewer than two samples between --start {start} and --end {end} "
                               f"(the run spans 0-{self.t[-1] - self.t[0]:g} s)")
        return Series(self.title, self.t[keep], self.x[keep], self.theta[keep], self.alpha[keep], self.grip[keep],
                      None if self.z is None else self.z[keep])


def from_bag(path: str | Path) -> Series:
    """Every body state of a recording (recording.body_states), gripping as `analyze --plot` decides it."""
    from .recording import body_states

    states = {s.tick: s for s in body_states(path)}
    ticks = sorted(states)
    if len(ticks) < 2:
        raise AnimateError(f"{path}: fewer than two body states to animate")
    st = [states[n] for n in ticks]
    t = np.array([s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in st])
    x = np.array([s.position for s in st], dtype=float)
    if not np.all(np.isfinite(x)):
        raise AnimateError(f"{path}: the recording has no body positions (a robot run without ground truth)")
    alpha = np.array([s.alpha for s in st], dtype=float)
    mu = np.array([s.friction_coefficient for s in st], dtype=float)
    rl = np.array([s.resting_length for s in st], dtype=float)
    grip = figures.gripping(alpha, mu, 0.5 * (np.nanmin(rl) + np.nanmax(rl)))
    z = np.array([s.height for s in st], dtype=float) if all(len(s.height) == x.shape[1] for s in st) else None
    return Series(Path(path).name, t, x, np.array([s.phase for s in st], dtype=float), alpha, grip, z)


def from_trajectory(traj, r: int, title: str) -> Series:
    """Run r of a reference-integrator trajectory (samples every record_dt)."""
    from plant_sim.chain import friction_coefficient

    cfg, x = traj.configs[r], traj.x[r]
    alpha = np.broadcast_to(traj.alpha[r], x.shape)
    grip = figures.gripping(alpha, friction_coefficient(x, traj.alpha[r]), cfg.L_bar * (1 - cfg.A))
    z = None if traj.z is None else traj.z[r] - cfg.module_radius  # the body with weight: centres -> lowest points
    return Series(title, traj.t, x, traj.theta[r], np.array(alpha), grip, z)


def _writer(out: Path, fps: float):
    from matplotlib import animation, rcParams

    if out.suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    ffmpeg = shutil.which("ffmpeg")
    try:
        import imageio_ffmpeg

        ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        pass
    if not ffmpeg:
        raise AnimateError(f"{out}: MP4 needs ffmpeg (pip install imageio-ffmpeg, as in requirements.txt, or an "
                           f"ffmpeg on PATH); GIF needs only Pillow")
    rcParams["animation.ffmpeg_path"] = ffmpeg
    return animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])


def _check_options(out: Path, fps: float, speed: float, start: float | None, end: float | None) -> None:
    """Refuse a bad output name, rate, speed or window, naming the option."""
    if out.suffix.lower() not in FORMATS:
        raise AnimateError(f"invalid --out {out}: the format comes from the name, one of {', '.join(FORMATS)}")
    if not fps > 0:
        raise AnimateError(f"invalid --fps {fps}: must be > 0")
    if not speed > 0:
        raise AnimateError(f"invalid --speed {speed}: must be > 0 (1 = real time)")
    for name, v in (("--start", start), ("--end", end)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise AnimateError(f"invalid {name} {v}: seconds from the start of the run, >= 0")
    if start is not None and end is not None and end <= start:
        raise AnimateError(f"invalid --end {end}: must be after --start {start}")


def animate(panels: list[Series], out: str | Path, *, fps: float = 15.0, speed: float = 1.0,
            start: float | None = None, end: float | None = None, dpi: int = 80, progress: bool = False,
            width: float = 6.5) -> int:
    """Write the panels side by side to out (.gif or .mp4); returns the number of frames."""
    out = Path(out)
    _check_options(out, fps, speed, start, end)
    panels = [p.window(start, end) for p in panels]
    writer = _writer(out, fps)  # before any drawing: a missing encoder is the first thing said
    plt = figures.pyplot()
    import matplotlib
    from matplotlib.collections import LineCollection

    span = min(p.t[-1] - p.t[0] for p in panels)
    n_frames = max(2, int(span / speed * fps) + 1)
    fig, axes = plt.subplots(2, len(panels), figsize=(width * len(panels), 4.4), squeeze=False,
                             gridspec_kw={"height_ratios": [1.1, 1]})
    twilight = matplotlib.colormaps["twilight"]
    updates = []
    for col, p in enumerate(panels):
        ax, rax = axes[0, col], axes[1, col]
        lo, hi = float(np.min(p.x)) - 0.3, float(np.max(p.x)) + 0.4
        ax.set_xlim(lo, hi)
        ax.set_ylim(-0.6, 0.45 + (0.0 if p.z is None else max(0.0, float(np.max(p.z)))))
        ax.set_yticks([])
        ax.set_xlabel("x (cm)")
        ax.axhline(-0.35, color="0.45", lw=1.0)
        for xc in range(math.floor(lo), math.ceil(hi) + 1):
            ax.plot([xc, xc], [-0.35, -0.42], color="0.45", lw=0.8)
        springs = LineCollection([], linewidths=4, capstyle="round")
        ax.add_collection(springs)
        legged = np.flatnonzero(p.alpha[0] > 0)
        legs = LineCollection([], linewidths=2.5)
        ax.add_collection(legs)
        (masses,) = ax.plot([], [], "o", mfc="tab:green", mec="k", ms=6, zorder=3)
        (head,) = ax.plot([], [], marker=">", color="saddlebrown", ms=10, zorder=4)
        label = ax.text(0.01, 0.95, "", transform=ax.transAxes, va="top", fontsize=9)
        ax.set_title(p.title, fontsize=10)
        figures.phase_raster(fig, rax, p.t, p.theta, pad=0.02)
        rax.set_xlabel("time (s)")
        cursor = rax.axvline(p.t[0], color="k", lw=1.5)

        def update(i, p=p, springs=springs, legs=legs, masses=masses, head=head, label=label, cursor=cursor,
                   legged=legged):
            t = p.t[0] + i * speed / fps
            j = min(len(p.t) - 1, int(np.searchsorted(p.t, t - 1e-9)))
            x, th = p.x[j], p.theta[j]
            y = np.zeros_like(x) if p.z is None else p.z[j]  # cm above the ground, as x
            springs.set_segments([[(x[k], y[k]), (x[k + 1], y[k + 1])] for k in range(len(x) - 1)])
            springs.set_color([twilight(float(np.mod(v, 2 * math.pi) / (2 * math.pi))) for v in th])
            legs.set_segments([[(x[m], y[m] - 0.05), (x[m], y[m] - 0.35)] for m in legged])
            legs.set_color(["tab:red" if p.grip[j, m] else "0.6" for m in legged])
            masses.set_data(x, y)
            head.set_data([x[-1] + 0.08], [y[-1]])
            com = float(np.mean(x) - np.mean(p.x[0]))
            label.set_text(f"t = {p.t[j]:6.2f} s   distance {com:+.2f} cm   (red legs grip)")
            cursor.set_xdata([p.t[j], p.t[j]])

        updates.append(update)
    fig.tight_layout()
    from matplotlib import animation

    anim = animation.FuncAnimation(fig, lambda i: [u(i) for u in updates], frames=n_frames, blit=False)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_frames, unit="frame", desc=f"animate {out.name}", leave=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        anim.save(str(out), writer=writer, dpi=dpi,
                  progress_callback=(lambda i, n: bar.update(1)) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
        plt.close(fig)
    return n_frames
