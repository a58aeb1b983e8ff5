"""Wand coverage per camera: sightings per image region, and which camera needs more where.

The image is cut into GRID x GRID regions; a region is covered once MIN_PER_REGION
sightings fell in it. A camera is done when COVERED_SHARE of its regions are covered (the
wand's volume rarely fills a view to its corners).
"""

from __future__ import annotations

import numpy as np

GRID = 4
MIN_PER_REGION = 20
COVERED_SHARE = 0.75
_ROWS = ("top", "upper middle", "lower middle", "bottom")
_COLS = ("left", "centre-left", "centre-right", "right")


class Coverage:
    """Sightings per GRID x GRID region of each camera's image.

    Args: sizes_px: {camera: (width, height)}.
    """

    def __init__(self, sizes_px: dict[str, tuple[int, int]]):
        self.sizes = dict(sizes_px)
        self.counts = {c: np.zeros((GRID, GRID), np.int64) for c in self.sizes}

    def add(self, camera: str, uv_px: np.ndarray) -> None:
        """Count (n, 2) pixel sightings of one camera."""
        w, h = self.sizes[camera]
        uv = np.asarray(uv_px, float).reshape(-1, 2)
        i = np.clip((uv[:, 1] * GRID / h).astype(int), 0, GRID - 1)
        j = np.clip((uv[:, 0] * GRID / w).astype(int), 0, GRID - 1)
        np.add.at(self.counts[camera], (i, j), 1)

    def share(self, camera: str) -> float:
        """Share of the camera's regions covered."""
        return float(np.mean(self.counts[camera] >= MIN_PER_REGION))

    def enough(self) -> bool:
        """Every camera has COVERED_SHARE of its regions covered."""
        return all(self.share(c) >= COVERED_SHARE for c in self.counts)

    def report(self) -> dict:
        """Per camera: sightings, regions covered, and the regions that need more."""
        out = {}
        for c, n in self.counts.items():
            short = [f"{_ROWS[i]} {_COLS[j]}" for i, j in zip(*np.nonzero(n < MIN_PER_REGION),
                                                              strict=True)]
            out[c] = {"sightings": int(n.sum()), "covered_share": self.share(c),
                      "needs_more": short, "per_region": n.tolist()}
        return out

    def text(self) -> str:
        """One line per camera: sightings, regions covered, where more is needed."""
        lines = []
        for c, r in self.report().items():
            need = r["needs_more"]
            where = (f"; wave more at {', '.join(need[:4])}" + (" ..." if len(need) > 4 else "")
                     if need else "")
            lines.append(f"{c}: {r['sightings']} sightings, {100 * r['covered_share']:.0f} % of"
                         f" {GRID * GRID} regions covered{where}")
        return "\n".join(lines)
