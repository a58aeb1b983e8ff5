"""Marker layout of a tracked object (`scene.toml`): names, nominal body-frame
coordinates, the markers that define F_B, and the trailing-edge stations.

File layout:

    [scene]
    name = "SmartX-Alpha-like wing"
    units = "mm"
    body_frame_markers = ["box_a", "box_b", "box_c"]
    [[markers]]
    name = "box_a"
    body_mm = [0.0, 0.0, 0.0]     # nominal position in F_B
    role = "body"                 # "body" | "fixed" | "trailing_edge"
    station = 0                   # 1..12 for fixed / trailing-edge LEDs, 0 otherwise
    module = 0                    # 1..6 for module LEDs, 0 for the wing box

F_B axes: x chordwise towards the trailing edge, y spanwise root -> tip,
z = x cross y (up, away from the cameras). A trailing-edge displacement z_i is
the F_B z coordinate of station i's trailing-edge LED minus its nominal value.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import tomli_w

from irtrack.records.errors import SceneError
from irtrack.records.file_safety import atomic_write, load_toml
from irtrack.records.values import number, numbers, text

FIX = "correct the scene file (layout: irtrack-synth's scene.toml)"

ROLES = ("body", "fixed", "trailing_edge")
_MARKER_KEYS = {"name", "body_mm", "role", "station", "module"}
_SCENE_KEYS = {"name", "units", "body_frame_markers"}


@dataclass(frozen=True, eq=False)
class MarkerLayout:
    """Known marker set. Arrays are indexed like `names`.

    Attributes:
        names: (n_markers,) marker names, unique.
        body_mm: (n_markers, 3) nominal positions in F_B [mm].
        roles: (n_markers,) one of ROLES.
        stations: (n_markers,) int, 1..n_stations for module LEDs, 0 otherwise.
        modules: (n_markers,) int, 1..n_modules for module LEDs, 0 otherwise.
        body_frame_markers: names of the (>= 3, non-collinear) markers defining F_B.
    """

    names: tuple[str, ...]
    body_mm: np.ndarray
    roles: tuple[str, ...]
    stations: np.ndarray
    modules: np.ndarray
    body_frame_markers: tuple[str, ...]
    name: str = "scene"
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        names = tuple(self.names)
        n = len(names)
        if len(set(names)) != n:
            repeated = sorted({m for m in names if names.count(m) > 1})
            raise SceneError(f"marker names must be unique; repeated: {', '.join(repeated)}")
        body = np.array(self.body_mm, dtype=np.float64).reshape(n, 3)
        if not np.all(np.isfinite(body)):
            raise SceneError("marker body_mm coordinates must be finite")
        body.setflags(write=False)
        bad = [r for r in self.roles if r not in ROLES]
        if bad:
            raise SceneError(f"unknown marker role(s) {bad}; expected one of {ROLES}")
        for attr in ("names", "roles", "body_frame_markers"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        object.__setattr__(self, "body_mm", body)
        object.__setattr__(self, "stations", np.asarray(self.stations, dtype=np.int64))
        object.__setattr__(self, "modules", np.asarray(self.modules, dtype=np.int64))
        missing = [m for m in self.body_frame_markers if m not in names]
        if len(self.body_frame_markers) < 3 or missing:
            raise SceneError(
                "the scene must name >= 3 markers that define F_B in"
                f" [scene] body_frame_markers; found {list(self.body_frame_markers)}"
                + (f", not in the marker list: {missing}" if missing else "")
            )
        p = body[self.body_frame_indices]
        if np.linalg.matrix_rank(p[1:] - p[0], tol=1.0) < 2:
            raise SceneError("the F_B markers are collinear; choose three non-collinear markers")
        te = self.stations[np.array(self.roles) == "trailing_edge"]
        if len(te) and sorted(te.tolist()) != list(range(1, len(te) + 1)):
            raise SceneError(f"trailing-edge stations must be 1..{len(te)}, found {sorted(te)}")

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise SceneError(f"no marker named {name!r} in scene '{self.name}'") from None

    @property
    def body_frame_indices(self) -> np.ndarray:
        """(3,) indices of the F_B markers."""
        return np.array([self.names.index(m) for m in self.body_frame_markers])

    @property
    def trailing_edge_indices(self) -> np.ndarray:
        """(n_stations,) marker index of each trailing-edge station, station 1 first."""
        te = [i for i, r in enumerate(self.roles) if r == "trailing_edge"]
        return np.array(sorted(te, key=lambda i: self.stations[i]), dtype=np.int64)

    @property
    def n_stations(self) -> int:
        return len(self.trailing_edge_indices)

    # -- TOML
    def to_toml_dict(self) -> dict:
        markers = [
            {
                "name": n,
                "body_mm": self.body_mm[i].tolist(),
                "role": self.roles[i],
                "station": int(self.stations[i]),
                "module": int(self.modules[i]),
            }
            for i, n in enumerate(self.names)
        ]
        scene = {"name": self.name, "units": "mm",
                 "body_frame_markers": list(self.body_frame_markers)}
        return {"scene": scene, "markers": markers, **({"extra": self.extra} if self.extra else {})}

    def save(self, path: str | os.PathLike) -> None:
        """Write the scene TOML atomically (irtrack.records.file_safety.atomic_write)."""
        atomic_write(path, lambda tmp: tmp.write_bytes(
            tomli_w.dumps(self.to_toml_dict()).encode()), "scene file")

    @staticmethod
    def from_toml_dict(doc: dict, where: str = "scene") -> MarkerLayout:
        """A layout from its TOML tables; every problem raises SceneError naming `where`
        (the file), the table or marker, the key and the fix."""
        unknown = set(doc) - {"scene", "markers", "extra"}
        if unknown:
            raise SceneError(f"{where}: unknown table(s) {sorted(unknown)}; expected [scene],"
                             " [[markers]] and [extra]")
        scene = doc.get("scene", {})
        if not isinstance(scene, dict):
            raise SceneError(f"{where}: scene must be the table [scene], found {scene!r}; {FIX}")
        if not isinstance(doc.get("markers", []), list) or not all(
                isinstance(r, dict) for r in doc.get("markers", [])):
            raise SceneError(f"{where}: markers must be [[markers]] tables, found"
                             f" {doc['markers']!r:.60}; {FIX}")
        if not isinstance(doc.get("extra", {}), dict):
            raise SceneError(f"{where}: extra must be a table [extra]; {FIX}")
        unknown = set(scene) - _SCENE_KEYS
        if unknown:
            raise SceneError(f"{where}: unknown key(s) in [scene]: {sorted(unknown)}")
        if scene.get("units", "mm") != "mm":
            raise SceneError(f"{where}: units must be 'mm', found {scene['units']!r}")
        if "body_frame_markers" not in scene:
            raise SceneError(
                f"{where}: [scene] has no body_frame_markers; name the three wing-box"
                " markers that define F_B"
            )
        err = {"error": SceneError, "fix": FIX}
        fb = scene["body_frame_markers"]
        if not isinstance(fb, list):
            raise SceneError(f"{where}: [scene] body_frame_markers: expected a list of >= 3"
                             f" marker names, found {fb!r}; {FIX}")
        fb = [text(m, f"{where}: [scene] body_frame_markers[{i}]", **err)
              for i, m in enumerate(fb)]
        rows = doc.get("markers", [])
        if not rows:
            raise SceneError(f"{where}: no [[markers]] entries; {FIX}")
        names, body, roles, stations, modules = [], [], [], [], []
        for i, row in enumerate(rows):
            unknown = set(row) - _MARKER_KEYS
            if unknown or "name" not in row or "body_mm" not in row:
                raise SceneError(
                    f"{where}: marker #{i} needs name and body_mm"
                    + (f"; unknown key(s) {sorted(unknown)}" if unknown else "") + f"; {FIX}"
                )
            at = f"{where}: marker #{i}"
            names.append(text(row["name"], f"{at} name", **err))
            at = f"{where}: marker {names[-1]!r}"
            body.append(numbers(row["body_mm"], (3,), f"{at} body_mm", **err))
            roles.append(text(row.get("role", "fixed"), f"{at} role", choices=ROLES, **err))
            stations.append(number(row.get("station", 0), f"{at} station", integer=True,
                                   low=0, **err))
            modules.append(number(row.get("module", 0), f"{at} module", integer=True, low=0,
                                  **err))
        try:
            return MarkerLayout(
                names=names, body_mm=body, roles=roles, stations=stations, modules=modules,
                body_frame_markers=fb,
                name=text(scene.get("name", "scene"), f"{where}: [scene] name", **err),
                extra=doc.get("extra", {}),
            )
        except SceneError as exc:
            raise SceneError(f"{where}: {exc}; {FIX}") from None

    @staticmethod
    def load(path: str | os.PathLike) -> MarkerLayout:
        doc = load_toml(path, "scene file", SceneError,
                        "write one (see irtrack-synth's scene.toml for the layout)")
        return MarkerLayout.from_toml_dict(doc, where=str(path))
