"""The `bodies` scenario: rigid bodies with marker sets flying paths that cross and pass
behind each other (irtrack-synth --scenario bodies --bodies N).

Bodies (names body_1 .. body_N): each carries 5 markers 28-45 mm from its origin (seeded;
no two distances of a set within 3 mm of each other, so no set is symmetric), and an
opaque core, a sphere of CORE_RADIUS_MM about its origin. Bodies 2k and 2k+1 (1-based)
form near-identical pairs: the second is the first with one marker moved TWIN_SHIFT_MM,
so a view of the other four cannot tell them apart.

Paths, in the rig's world frame (centred on synthetic_data.smartx_rig.TARGET_WORLD_MM),
straight lines at SPEED_MM_S through crossing points reached at the middle of the clip
(t = T / 2, whatever its length), with a small sinusoidal wobble, each body turning at
its own constant rate:
- pair 1-2 crosses head on along x at x = -120 mm, body 1 above (z +55), body 2 below
  (z -55): from the cameras below, body 1 passes behind body 2;
- pair 3-4 crosses along y at x = +120 mm, the same way;
- bodies 5.. circle the rim at alternating heights.
An opaque ball (OCCLUDER_RADIUS_MM) sits on body 3's path where it is at 0.15 T: body 3
flies through it, fully hidden for a while, then shows again.

Occlusion: a marker is hidden from a camera when the segment between them passes through
a core (its own body's included) or the ball. Markers are isotropic (retro-reflective
spheres), as the wand's LEDs. The sets written under bodies/ are the true geometry.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from irtrack.bodies.uniqueness import check_set
from irtrack.records.errors import ConfigError
from irtrack.records.marker_set import MarkerSet
from synthetic_data.smartx_rig import TARGET_WORLD_MM

MARKERS_PER_BODY = 5
MARKER_RADIUS_MM = (28.0, 45.0)
MIN_MARKER_GAP_MM = 18.0
MIN_DISTANCE_GAP_MM = 3.0
TWIN_SHIFT_MM = 10.0
TOLERANCE_MM = 1.0
CORE_RADIUS_MM = 14.0
OCCLUDER_RADIUS_MM = 55.0
SPEED_MM_S = 350.0
TURN_DEG_S = 90.0
WOBBLE_MM = 8.0
MAX_BODIES = 12
MAX_TWIN_TRIES = 2000  # over seeds 0-79 a twin that exists takes <= 1367
SET_STREAM = 0xB0D1


def body_names(n: int) -> list[str]:
    return [f"body_{i + 1}" for i in range(n)]


def make_sets(n: int, seed: int) -> list[MarkerSet]:
    """n seeded marker sets; every second one the near-identical twin of the one before.

    Some sets admit no well-spread twin (every 10 mm shift of the last marker brings two
    distances within MIN_DISTANCE_GAP_MM): after MAX_TWIN_TRIES shifts the pair's first set
    is drawn again."""
    if int(n) != n or not 1 <= n <= MAX_BODIES:
        raise ConfigError(f"--bodies {n}: expected 1 to {MAX_BODIES} bodies, e.g. --bodies 4")
    rng = np.random.default_rng([int(seed), SET_STREAM])
    names = tuple(f"m{i + 1}" for i in range(MARKERS_PER_BODY))
    bodies = body_names(n)
    sets: list[MarkerSet] = []
    for i in range(0, n, 2):
        while True:
            body = _distinct_body(rng, bodies[i], names, sets)
            twin = _twin(rng, body) if i + 1 < n else None
            if i + 1 == n or twin is not None:
                break
        sets.append(_set(bodies[i], names, body))
        if twin is not None:
            sets.append(_set(bodies[i + 1], names, twin))
    return sets


def _distinct_body(rng, name, names, sets) -> np.ndarray:
    """A well-spread set of markers [mm] that check_set finds like none of `sets`."""
    while True:
        d = rng.normal(size=(MARKERS_PER_BODY, 3))
        r = rng.uniform(*MARKER_RADIUS_MM, size=(MARKERS_PER_BODY, 1))
        body = r * d / np.linalg.norm(d, axis=1, keepdims=True)
        if _well_spread(body) and not check_set(_set(name, names, body), sets).similar:
            return body


def _twin(rng, body: np.ndarray) -> np.ndarray | None:
    """body with its last marker moved TWIN_SHIFT_MM in a random direction, still well
    spread; None when MAX_TWIN_TRIES directions all fail."""
    for _ in range(MAX_TWIN_TRIES):
        shift = rng.normal(size=3)
        moved = body.copy()
        moved[-1] += TWIN_SHIFT_MM * shift / np.linalg.norm(shift)
        if _well_spread(moved):
            return moved
    return None


def _set(name, names, body) -> MarkerSet:
    return MarkerSet(name, names, body, TOLERANCE_MM, True, np.zeros(3))


@lru_cache
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _well_spread(body: np.ndarray) -> bool:
    """Markers >= MIN_MARKER_GAP_MM apart, no two distances within MIN_DISTANCE_GAP_MM."""
    iu = _pairs(len(body))
    d = np.sort(np.linalg.norm(body[:, None] - body[None], axis=-1)[iu])
    r = np.linalg.norm(body, axis=1)
    return bool(d[0] >= MIN_MARKER_GAP_MM and np.diff(d).min() >= MIN_DISTANCE_GAP_MM
                and r.min() > CORE_RADIUS_MM + 5)


@dataclass(frozen=True, eq=False)
class BodyScene:
    """N bodies on their paths, as pure functions of time.

    Attributes:
        sets: (N,) the bodies' marker sets.
        duration_s: T, the clip's length [s] (the crossings happen at T / 2).
        body_of: (n_markers,) body index of each rendered marker (bodies in order).
        marker_names: (n_markers,) "body/marker".
        occluder_mm: (3,) centre of the opaque ball, or None (fewer than 3 bodies).
    """

    sets: tuple[MarkerSet, ...]
    duration_s: float
    seed: int

    @property
    def body_of(self) -> np.ndarray:
        return np.concatenate([np.full(len(s), i) for i, s in enumerate(self.sets)])

    @property
    def marker_names(self) -> tuple[str, ...]:
        return tuple(f"{s.name}/{m}" for s in self.sets for m in s.names)

    def _lines(self):
        """(start (N, 3) at T/2, direction (N, 3), wobble axis (N, 3)) of the straight paths."""
        n = len(self.sets)
        c = np.asarray(TARGET_WORLD_MM, dtype=np.float64)
        start, direction, wobble = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        for i in range(n):
            pair, second = divmod(i, 2)
            up = -55.0 if second else 55.0
            if pair == 0:
                start[i] = c + (-120.0, 20.0 if second else -20.0, up)
                direction[i] = (-1.0, 0.0, 0.0) if second else (1.0, 0.0, 0.0)
            elif pair == 1:
                start[i] = c + (140.0 if second else 100.0, 0.0, up)
                direction[i] = (0.0, -1.0, 0.0) if second else (0.0, 1.0, 0.0)
            else:
                a = 2 * np.pi * (i - 4) / max(1, n - 4)
                start[i] = c + (230.0 * np.cos(a), 230.0 * np.sin(a), 40.0 * (-1) ** i)
                direction[i] = (-np.sin(a), np.cos(a), 0.0)
            wobble[i] = (0.0, 0.0, 1.0)
        return start, direction, wobble

    @property
    def occluder_mm(self) -> np.ndarray | None:
        if len(self.sets) < 3:
            return None
        start, direction, _ = self._lines()
        return start[2] + direction[2] * SPEED_MM_S * (0.15 - 0.5) * self.duration_s

    def poses(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(R_world_from_body (N, 3, 3), origin (N, 3) [mm]) at time t_s."""
        start, direction, wobble = self._lines()
        dt = float(t_s) - 0.5 * self.duration_s
        rng = np.random.default_rng([int(self.seed), SET_STREAM, 1])
        n = len(self.sets)
        r0 = Rotation.random(n, random_state=rng)
        axes = rng.normal(size=(n, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        phase = rng.uniform(0, 2 * np.pi, n)
        R = (Rotation.from_rotvec(axes * np.deg2rad(TURN_DEG_S) * dt) * r0).as_matrix()
        x = start + direction * SPEED_MM_S * dt + wobble * (
            WOBBLE_MM * np.sin(2 * np.pi * 1.5 * float(t_s) + phase))[:, None]
        rim = np.arange(n) >= 4
        if rim.any():  # the rim bodies circle instead of flying straight
            a = np.arctan2(start[rim, 1] - TARGET_WORLD_MM[1], start[rim, 0] - TARGET_WORLD_MM[0])
            a = a + SPEED_MM_S / 230.0 * dt
            x[rim, 0] = TARGET_WORLD_MM[0] + 230.0 * np.cos(a)
            x[rim, 1] = TARGET_WORLD_MM[1] + 230.0 * np.sin(a)
        return R, x

    def positions_mm(self, times_s) -> np.ndarray:
        """(n_t,) times [s] -> (n_t, n_markers, 3) world positions [mm]."""
        out = []
        for t in np.asarray(times_s, dtype=np.float64).reshape(-1):
            R, x = self.poses(t)
            out.append(np.concatenate([s.body_mm @ R[i].T + x[i]
                                       for i, s in enumerate(self.sets)]))
        return np.stack(out)

    def hidden(self, t_s: float, camera_centres_mm: np.ndarray) -> np.ndarray:
        """(n_cams, n_markers) bool: the segment camera -> marker crosses a core or the ball."""
        _, x = self.poses(t_s)
        p = self.positions_mm([t_s])[0]  # (k, 3)
        balls = [(c, CORE_RADIUS_MM) for c in x]
        if self.occluder_mm is not None:
            balls.append((self.occluder_mm, OCCLUDER_RADIUS_MM))
        cams = np.asarray(camera_centres_mm, dtype=np.float64)
        seg = p[None] - cams[:, None]  # (c, k, 3) camera -> marker
        length2 = np.sum(seg**2, axis=-1)
        out = np.zeros(seg.shape[:2], bool)
        for centre, radius in balls:
            s = np.clip(np.sum((centre - cams[:, None]) * seg, axis=-1) / length2, 0.0, 1.0)
            closest = cams[:, None] + s[..., None] * seg
            out |= np.sum((closest - centre) ** 2, axis=-1) < radius**2
        return out

    def truth_rows(self, frame: int, t_s: float, visible: np.ndarray) -> list[list]:
        """truth_bodies.csv rows of one frame; visible (n_cams, n_markers) bool."""
        R, x = self.poses(t_s)
        seen = visible.sum(axis=0) >= 2
        body_of = self.body_of
        rows = []
        for i, s in enumerate(self.sets):
            qx, qy, qz, qw = Rotation.from_matrix(R[i]).as_quat()
            if qw < 0:
                qx, qy, qz, qw = -qx, -qy, -qz, -qw
            pivot = R[i] @ s.pivot_mm + x[i]
            rows.append([frame, s.name, *(f"{v:.6f}" for v in pivot),
                         *(f"{v:.9f}" for v in (qw, qx, qy, qz)),
                         int(np.count_nonzero(seen[body_of == i]))])
        return rows


TRUTH_COLUMNS = ["frame", "body", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz",
                 "markers_visible"]


def make_body_scene(n_bodies: int, n_frames: int, fps: float, seed: int) -> BodyScene:
    return BodyScene(tuple(make_sets(n_bodies, seed)), float(n_frames) / float(fps), int(seed))
