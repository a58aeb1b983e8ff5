"""Marker sets: the markers of a rigid body in its own coordinates (`NAME.toml`).

File layout (docs/marker_sets.md):

    [body]
    name = "drone_a"
    units = "mm"
    pivot_mm = [0.0, 0.0, 0.0]        # optional: the point whose position is reported
    tolerance_mm = 1.0                # optional default of the per-marker tolerance
    [[markers]]
    name = "m1"
    body_mm = [12.5, -30.0, 4.0]      # position in body coordinates [mm]
    tolerance_mm = 1.0                # optional: how far it may sit from there [mm]
    rigid = true                      # optional: false = a moving LED (not fitted)

A pose maps body to world coordinates, p_world = R_world_from_body @ p_body + t_mm; the
reported position is that of the pivot, R @ pivot_mm + t_mm. Only the rigid markers
(>= 3, not on one line) define the pose; moving markers (the wing's morphing LEDs) are
carried along and expressed in body coordinates, never fitted.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from irtrack.records.errors import SceneError
from irtrack.records.file_safety import atomic_write, load_toml
from irtrack.records.values import number, numbers, text

FIX = "correct the marker-set file (layout: docs/marker_sets.md)"
DEFAULT_TOLERANCE_MM = 1.0
_BODY_KEYS = {"name", "units", "pivot_mm", "tolerance_mm"}
_MARKER_KEYS = {"name", "body_mm", "tolerance_mm", "rigid"}


@dataclass(frozen=True, eq=False)
class MarkerSet:
    """A rigid body's markers. Arrays are indexed like `names`.

    Attributes:
        name: the body's name (unique among the sets tracked together).
        names: (n,) marker names, unique.
        body_mm: (n, 3) marker positions in body coordinates [mm].
        tolerance_mm: (n,) > 0, how far a measured marker may sit from its fitted place.
        rigid: (n,) bool, the markers that define the pose (>= 3, not collinear).
        pivot_mm: (3,) the reported point in body coordinates [mm].
    """

    name: str
    names: tuple[str, ...]
    body_mm: np.ndarray
    tolerance_mm: np.ndarray
    rigid: np.ndarray
    pivot_mm: np.ndarray

    def __post_init__(self):
        names = tuple(self.names)
        n = len(names)
        if len(set(names)) != n:
            repeated = sorted({m for m in names if names.count(m) > 1})
            raise SceneError(f"marker set '{self.name}': repeated marker name(s) {repeated}")
        body = np.array(self.body_mm, dtype=np.float64).reshape(n, 3)
        tol = np.broadcast_to(np.asarray(self.tolerance_mm, dtype=np.float64), (n,)).copy()
        rigid = np.broadcast_to(np.asarray(self.rigid, dtype=bool), (n,)).copy()
        pivot = np.asarray(self.pivot_mm, dtype=np.float64).reshape(3)
        if not (np.isfinite(body).all() and np.isfinite(pivot).all()):
            raise SceneError(f"marker set '{self.name}': body_mm and pivot_mm must be finite")
        if not (np.isfinite(tol).all() and (tol > 0).all()):
            raise SceneError(f"marker set '{self.name}': tolerance_mm must be > 0, found"
                             f" {tol.tolist()}")
        p = body[rigid]
        if len(p) < 3 or np.linalg.svd(p - p.mean(axis=0), compute_uv=False)[1] < 1.0:
            raise SceneError(f"marker set '{self.name}': needs >= 3 rigid markers not on one"
                             f" line (spread >= 1 mm), found {len(p)}")
        for a in (body, tol, rigid, pivot):
            a.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "body_mm", body)
        object.__setattr__(self, "tolerance_mm", tol)
        object.__setattr__(self, "rigid", rigid)
        object.__setattr__(self, "pivot_mm", pivot)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def rigid_indices(self) -> np.ndarray:
        """(k,) int64 indices of the rigid markers (the pose's fit)."""
        return np.flatnonzero(self.rigid).astype(np.int64)

    def rigid_part(self) -> MarkerSet:
        """The set of the rigid markers only (what identification and tracking see)."""
        k = self.rigid_indices
        return MarkerSet(self.name, tuple(self.names[i] for i in k), self.body_mm[k],
                         self.tolerance_mm[k], np.ones(len(k), bool), self.pivot_mm)

    # -- TOML
    def to_toml_dict(self) -> dict:
        markers = []
        for i, n in enumerate(self.names):
            row = {"name": n, "body_mm": [float(v) for v in self.body_mm[i]],
                   "tolerance_mm": float(self.tolerance_mm[i])}
            if not self.rigid[i]:
                row["rigid"] = False
            markers.append(row)
        body = {"name": self.name, "units": "mm",
                "pivot_mm": [float(v) for v in self.pivot_mm]}
        return {"body": body, "markers": markers}

    def save(self, path: str | os.PathLike, inputs=()) -> None:
        """Write the set's TOML atomically (an old file is kept as .bak)."""
        atomic_write(path, lambda tmp: tmp.write_bytes(
            tomli_w.dumps(self.to_toml_dict()).encode()), "marker-set file", inputs)

    @staticmethod
    def from_toml_dict(doc: dict, where: str = "marker set") -> MarkerSet:
        """A set from its TOML tables; every problem raises SceneError naming `where`, the
        table or marker, the key and the fix."""
        err = {"error": SceneError, "fix": FIX}
        unknown = set(doc) - {"body", "markers"}
        if unknown:
            raise SceneError(f"{where}: unknown table(s) {sorted(unknown)}; expected [body] and"
                             f" [[markers]]; {FIX}")
        body = doc.get("body")
        if not isinstance(body, dict):
            raise SceneError(f"{where}: no [body] table; {FIX}")
        if set(body) - _BODY_KEYS:
            raise SceneError(f"{where}: unknown key(s) in [body]: {sorted(set(body) - _BODY_KEYS)}"
                             f"; {FIX}")
        if body.get("units", "mm") != "mm":
            raise SceneError(f"{where}: units must be 'mm', found {body['units']!r}; {FIX}")
        name = text(body.get("name"), f"{where}: [body] name", **err)
        default_tol = number(body.get("tolerance_mm", DEFAULT_TOLERANCE_MM),
                             f"{where}: [body] tolerance_mm", low=1e-6, **err)
        pivot = numbers(body.get("pivot_mm", [0.0, 0.0, 0.0]), (3,), f"{where}: [body] pivot_mm",
                        **err)
        rows = doc.get("markers", [])
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows) or not rows:
            raise SceneError(f"{where}: markers must be [[markers]] tables (>= 3); {FIX}")
        names, pos, tol, rigid = [], [], [], []
        for i, row in enumerate(rows):
            if set(row) - _MARKER_KEYS or "name" not in row or "body_mm" not in row:
                raise SceneError(f"{where}: marker #{i} needs name and body_mm (keys"
                                 f" {sorted(_MARKER_KEYS)}), found {sorted(row)}; {FIX}")
            names.append(text(row["name"], f"{where}: marker #{i} name", **err))
            at = f"{where}: marker {names[-1]!r}"
            pos.append(numbers(row["body_mm"], (3,), f"{at} body_mm", **err))
            tol.append(number(row.get("tolerance_mm", default_tol), f"{at} tolerance_mm",
                              low=1e-6, **err))
            if not isinstance(row.get("rigid", True), bool):
                raise SceneError(f"{at} rigid: expected true or false, found"
                                 f" {row['rigid']!r}; {FIX}")
            rigid.append(row.get("rigid", True))
        try:
            return MarkerSet(name, tuple(names), np.array(pos), np.array(tol), np.array(rigid),
                             pivot)
        except SceneError as exc:
            raise SceneError(f"{where}: {exc}; {FIX}") from None

    @staticmethod
    def load(path: str | os.PathLike) -> MarkerSet:
        doc = load_toml(path, "marker-set file", SceneError,
                        "create one with irtrack-bodies create (docs/marker_sets.md)")
        return MarkerSet.from_toml_dict(doc, where=str(path))

    @staticmethod
    def from_layout(layout, rigid_indices) -> MarkerSet:
        """The wing (an irtrack.records.markers.MarkerLayout) as a set: `rigid_indices` (the markers
        F_B is fitted to) rigid, the other LEDs moving; pivot at F_B's origin."""
        rigid = np.zeros(len(layout), bool)
        rigid[np.asarray(rigid_indices, dtype=np.int64)] = True
        return MarkerSet(layout.name, layout.names, layout.body_mm, DEFAULT_TOLERANCE_MM,
                         rigid, np.zeros(3))


def load_sets(folder: str | os.PathLike) -> list[MarkerSet]:
    """Every *.toml marker set of a folder, by file name; SceneError when there is none or two
    share a name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SceneError(f"marker-set folder {folder} does not exist or is not a folder; pass"
                         " the folder of NAME.toml files (irtrack-bodies create writes them)")
    sets = [MarkerSet.load(p) for p in sorted(folder.glob("*.toml"))]
    if not sets:
        raise SceneError(f"marker-set folder {folder} holds no *.toml marker set; create one"
                         " with irtrack-bodies create")
    names = [s.name for s in sets]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise SceneError(f"marker-set folder {folder}: body name(s) {repeated} used by more"
                         " than one file; give each body its own name")
    return sets
