"""The body as a Foxglove 3-D scene (`foxglove.SceneUpdate`, `foxglove.FrameTransforms`, JSON).

Pure functions of a body state (numpy only, no rclpy): a sphere per mass, the springs
between them coloured by their segment's phase, a leg under every legged mass (red while
it grips, grey while it slides), a row of phase tiles beside the body, and the ground with
a line every centimetre so the crawl is visible. Positions are in metres (the body's cm /
100), as the plant's MarkerArray; the scene is in frame `world`, and the transforms give
`body` (the MarkerArray's frame, = world) and `caterpillar` (at the centre of mass, the
frame Foxglove follows).
"""

from __future__ import annotations

import colorsys
import math

import numpy as np

from ..science import figures

SCENE_TOPIC = "/caterpillar/scene"
TF_TOPIC = "/caterpillar/scene/tf"
METRICS_TOPIC = "/caterpillar/scene/metrics"
WORLD, FOLLOW, MARKER_FRAME = "world", "caterpillar", "body"
CM = 0.01  # the body is in cm, the scene in m
MASS_D, LEG_H, LEG_W = 0.0022, 0.002, 0.0008
GRIP = {"r": 0.85, "g": 0.1, "b": 0.1, "a": 1.0}
SLIDE = {"r": 0.55, "g": 0.55, "b": 0.55, "a": 1.0}
MASS = {"r": 0.35, "g": 0.75, "b": 0.3, "a": 1.0}
GROUND = {"r": 0.82, "g": 0.78, "b": 0.7, "a": 1.0}
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def stamp(ns: int) -> dict:
    """A time in ns as a Foxglove timestamp {sec, nsec}."""
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def phase_color(theta: float) -> dict:
    """A cyclic colour for a phase: hue = theta / 2 pi (0 and 2 pi are the same red)."""
    r, g, b = colorsys.hsv_to_rgb((theta % (2 * math.pi)) / (2 * math.pi), 0.85, 0.95)
    return {"r": r, "g": g, "b": b, "a": 1.0}


def _pose(x: float, y: float = 0.0, z: float = 0.0) -> dict:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": dict(IDENTITY)}


def _point(x: float, y: float = 0.0, z: float = 0.0) -> dict:
    return {"x": x, "y": y, "z": z}


class GripCriterion:
    """figures.gripping with the middle of the resting-length range seen so far (as `analyze`
    takes it from a whole recording; a live view has only what it has seen)."""

    def __init__(self) -> None:
        self.lo, self.hi = math.inf, -math.inf

    def __call__(self, alpha, mu, resting_length) -> np.ndarray:
        """The masses that grip (bool per mass), judged by the middle of the resting lengths seen so far."""
        rl = np.asarray(resting_length, dtype=float)
        if rl.size and np.all(np.isfinite(rl)):
            self.lo, self.hi = min(self.lo, float(rl.min())), max(self.hi, float(rl.max()))
        mid = 0.5 * (self.lo + self.hi) if self.hi >= self.lo else 0.0
        return figures.gripping(alpha, mu, mid)


def scene_update(t_ns: int, position, alpha, gripping, phase, height=()) -> dict:
    """One `foxglove.SceneUpdate` (JSON) of the body at time t_ns; `height` (cm, BodyState's: each
    module's lowest point above the ground plane) lifts each mass and its leg, empty on the line."""
    x = np.asarray(position, dtype=float) * CM
    alpha = np.asarray(alpha, dtype=float)
    grip = np.asarray(gripping, dtype=bool)
    phase = np.asarray(phase, dtype=float)
    h = np.asarray(height, dtype=float) * CM
    lift = h if h.shape == x.shape else np.zeros_like(x)
    z = LEG_H + MASS_D / 2 + lift  # masses ride on their legs; the ground is z = 0
    spheres = [{"pose": _pose(float(xi), 0.0, float(zi)), "size": _point(MASS_D, MASS_D, MASS_D), "color": MASS}
               for xi, zi in zip(x, z)]
    legs = [{"pose": _pose(float(x[i]), 0.0, float(lift[i]) + LEG_H / 2), "size": _point(LEG_W, LEG_W, LEG_H),
             "color": GRIP if grip[i] else SLIDE} for i in range(len(x)) if alpha[i] > 0]
    springs_pts, springs_cols, tiles = [], [], []
    for k, th in enumerate(phase[: len(x) - 1]):
        c = phase_color(float(th))
        springs_pts += [_point(float(x[k]), 0.0, float(z[k])), _point(float(x[k + 1]), 0.0, float(z[k + 1]))]
        springs_cols += [c, c]
        tiles.append({"pose": _pose(float(0.5 * (x[k] + x[k + 1])), -0.004, 0.0005),
                      "size": _point(max(1e-4, 0.8 * float(x[k + 1] - x[k])), 0.0015, 0.001), "color": c})
    springs = {"type": 2, "pose": _pose(0.0), "thickness": 0.0008, "scale_invariant": False,
               "points": springs_pts, "color": MASS, "colors": springs_cols, "indices": []}
    com = float(x.mean()) if len(x) else 0.0
    lo, hi = math.floor(com / CM) - 10, math.ceil(com / CM) + 10  # a line every cm, 10 cm either side
    grid_pts = [p for xc in range(lo, hi + 1) for p in (_point(xc * CM, -0.01, 0.00005), _point(xc * CM, 0.01, 0.00005))]
    grid = {"type": 2, "pose": _pose(0.0), "thickness": 0.0002, "scale_invariant": False, "points": grid_pts,
            "color": {"r": 0.45, "g": 0.42, "b": 0.38, "a": 1.0}, "colors": [], "indices": []}
    ground = {"pose": _pose(com, 0.0, -0.0005), "size": _point(0.2 + 0.02, 0.02, 0.001), "color": GROUND}
    head = {"pose": _pose(float(x[-1]) + 0.002, 0.0, float(z[-1]) + 0.003), "billboard": True, "font_size": 12.0,
            "scale_invariant": True, "color": {"r": 0.2, "g": 0.2, "b": 0.2, "a": 1.0}, "text": "head"} if len(x) else None
    entity = {"timestamp": stamp(t_ns), "frame_id": WORLD, "id": "caterpillar", "lifetime": stamp(0),
              "frame_locked": False, "metadata": [], "arrows": [], "cubes": [ground] + legs + tiles,
              "spheres": spheres, "cylinders": [], "lines": [springs, grid], "triangles": [],
              "texts": [head] if head else [], "models": []}
    return {"deletions": [], "entities": [entity]}


def frame_transforms(t_ns: int, position) -> dict:
    """`foxglove.FrameTransforms` (JSON): world -> body (identity: the MarkerArray's frame) and
    world -> caterpillar (at the centre of mass, for Foxglove's follow mode)."""
    com = float(np.mean(np.asarray(position, dtype=float))) * CM
    t = stamp(t_ns)
    return {"transforms": [
        {"timestamp": t, "parent_frame_id": WORLD, "child_frame_id": MARKER_FRAME,
         "translation": _point(0.0), "rotation": dict(IDENTITY)},
        {"timestamp": t, "parent_frame_id": WORLD, "child_frame_id": FOLLOW,
         "translation": _point(com), "rotation": dict(IDENTITY)}]}


def metrics(position, start_com: float, phase) -> dict:
    """Numbers for Foxglove's plots that no single field holds: the centre of mass (cm), the
    distance it travelled since the bridge first saw the body (cm), the rear-to-front phase lag."""
    from ..science.analysis import phase_lag_series

    com = float(np.mean(position))
    lag = float(phase_lag_series(np.asarray(phase, dtype=float)[None, :])[0]) if len(phase) > 1 else 0.0
    return {"com_cm": com, "distance_cm": com - start_com, "phase_lag_rad": lag}
