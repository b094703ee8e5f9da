"""Maps of a study's table (explore.py): the gait class and the speed over two parameters.

For each value of an optional facet (say the leg layout), two panels: the gait
class (`gait_of`: the gait, or "no wave"; the most frequent over the seeds and any
other varied parameter; ties go to the first in GAITS order) and the mean speed. A grid design is drawn as a grid
of cells, one per pair of values (evenly spaced whatever the values are, labelled
with them); a sampled design (random, lhs) as one dot per point.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .figures import pyplot

GAITS = ("crawling", "inching", "retrograde", "stalled", "no wave")
GAIT_COLOR = {"crawling": "tab:orange", "inching": "tab:green", "retrograde": "tab:purple", "stalled": "0.8",
              "no wave": "0.45"}


def gait_of(row: dict[str, Any]) -> str:
    """A row's class on a map: its gait, or "no wave" where no travelling wave formed (the segments
    contract nearly in unison, explore.WAVE_RAD_PER_PAIR), whatever the gait classifier says."""
    return row["gait"] if row.get("wave", True) else "no wave"


def cells(rows: Sequence[dict[str, Any]], x: str, y: str) -> dict[tuple, dict[str, Any]]:
    """(x value, y value) -> {"gait": the most frequent class, "speed_cm_s": the mean, "n": rows}."""
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r[x], r[y]), []).append(r)
    out = {}
    for xy, rs in groups.items():
        counts = Counter(gait_of(r) for r in rs)
        best = max(counts.values())
        out[xy] = {"gait": next(g for g in GAITS if counts.get(g) == best),
                   "speed_cm_s": float(np.mean([r["speed_cm_s"] for r in rs])), "n": len(rs)}
    return out


def draw(table, x: str, y: str, path: str | Path, facet: str | None = None, title: str | None = None) -> Path:
    """The gait and speed map of `table` (a pyarrow Table or a list of row dicts) over x and y,
    one row of panels per value of `facet`; written to `path` (PNG)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    rows = table.to_pylist() if hasattr(table, "to_pylist") else list(table)
    for name in (x, y, *([facet] if facet else [])):
        if not rows or name not in rows[0]:
            raise ValueError(f"the table has no column {name!r}")
    facets = sorted({r[facet] for r in rows}, key=str) if facet else [None]
    plt = pyplot()
    fig, axes = plt.subplots(len(facets), 2, figsize=(10, 3.6 * len(facets)), squeeze=False)
    speeds = [r["speed_cm_s"] for r in rows]
    vmax = max(abs(min(speeds)), abs(max(speeds)), 1e-9)
    cmap_gait = ListedColormap([GAIT_COLOR[g] for g in GAITS])
    for row, fv in enumerate(facets):
        sub = [r for r in rows if facet is None or r[facet] == fv]
        c = cells(sub, x, y)
        xs, ys = sorted({k[0] for k in c}), sorted({k[1] for k in c})
        ax_g, ax_s = axes[row]
        if len(c) == len(xs) * len(ys):  # a full grid of cells
            gait = np.array([[GAITS.index(c[(a, b)]["gait"]) for a in xs] for b in ys])
            speed = np.array([[c[(a, b)]["speed_cm_s"] for a in xs] for b in ys])
            ax_g.imshow(gait, origin="lower", cmap=cmap_gait, vmin=-0.5, vmax=len(GAITS) - 0.5, aspect="auto")
            img = ax_s.imshow(speed, origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax, aspect="auto")
            for ax in (ax_g, ax_s):
                ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xs])
                ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else str(v) for v in ys])
        else:  # sampled points
            px, py = [k[0] for k in c], [k[1] for k in c]
            ax_g.scatter(px, py, c=[GAIT_COLOR[v["gait"]] for v in c.values()], s=18, edgecolors="none")
            img = ax_s.scatter(px, py, c=[v["speed_cm_s"] for v in c.values()], cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                               s=18, edgecolors="none")
        label = f"{facet} = {fv}" if facet else ""
        ax_g.set_title(f"gait{', ' + label if label else ''}")
        ax_s.set_title(f"speed (cm/s){', ' + label if label else ''}")
        fig.colorbar(img, ax=ax_s, label="cm/s")
        for ax in (ax_g, ax_s):
            ax.set_xlabel(x)
            ax.set_ylabel(y)
    top = 1.0 - 0.55 / (3.6 * len(facets))  # room above the panels for the title and the legend, in figure units
    if title:
        fig.suptitle(title, y=1.0, va="top")
    fig.legend(handles=[Patch(color=GAIT_COLOR[g], label=g) for g in GAITS], loc="upper center", ncol=len(GAITS),
               frameon=False, bbox_to_anchor=(0.5, top + (0.35 if title else 0.55) / (3.6 * len(facets))))
    fig.tight_layout(rect=(0, 0, 1, top))
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
