"""What the cameras look at in irtrack-synth datasets: motions as pure functions of time.

`make_motion_scenario(name, n_frames, fps, seed)` gives a `MotionScenario` (not the
closed loop's irtrack.closedloop.experiments.scenario.Scenario) for one of MOTION_SCENARIOS:
- "static": the wing in its baseline pose, no morphing;
- "morph": every trailing-edge station follows z_i(t) = A sin(omega t + i pi / 6)
  (A = 4 mm, the paper's tracking amplitude) while the whole wing pitches and heaves
  (MORPH_MOTION, a synthetic_data.wing.WingMotion);
- "wand": a waved calibration wand (synthetic_data.wand), optionally followed by
  `ground_frames` frames of the ground square alone (as when a rig's world frame is
  set after wanding);
- "bodies": `n_bodies` rigid bodies crossing and occluding each other
  (synthetic_data.bodies.BodyScene).
A MotionScenario gives, for times t [s], marker positions (n_t, n_markers, 3) in the
world [mm], the markers lit in a frame, their emission axes (k, 3) (None for the
wand's isotropic LEDs) and, for the wing, the true z (12,) [mm] and pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import ConfigError
from irtrack.records.markers import MarkerLayout
from synthetic_data.bodies import BodyScene, make_body_scene
from synthetic_data.wand import WAND_OFFSETS_MM, ground_square_markers, wand_frames
from synthetic_data.wing import (
    BASELINE_POSE,
    WingMotion,
    WingPose,
    default_layout,
    led_normals_world,
    marker_positions_world,
)

MOTION_SCENARIOS = ("static", "morph", "wand", "bodies")

# morph scenario: every station follows a sinusoid of the paper's tracking amplitude
MORPH_AMPLITUDE_MM = 4.0  # Sun et al. 2022, Sec. IV: A_m = 4 mm
MORPH_OMEGA_RAD_S = 6.0
MORPH_MOTION = WingMotion(pitch_amplitude_deg=0.5, pitch_frequency_hz=1.0,
                          heave_amplitude_mm=1.5, heave_frequency_hz=12.0)


@dataclass(frozen=True, eq=False)
class MotionScenario:
    """What the cameras look at, as pure functions of time.

    Attributes:
        name: one of MOTION_SCENARIOS.
        layout: the scene written to scene.toml (None for "bodies").
        marker_names: (n_markers,) names of the rendered LEDs, in array order.
        kind: "wing", "wand" or "bodies".
        bodies: the BodyScene of "bodies".
    """

    name: str
    layout: MarkerLayout | None
    marker_names: tuple[str, ...]
    kind: str
    fps: float
    _wand_frames_mm: np.ndarray | None = None  # (n_wand_frames, n_wand_leds, 3)
    ground_frames: int = 0  # wand: frames after the wanding that show the ground square
    bodies: BodyScene | None = None

    def active(self, frame: int) -> np.ndarray:
        """(k,) indices of the markers lit in `frame` (wand, then the ground square)."""
        n = len(self.marker_names)
        if self.kind in ("wing", "bodies"):
            return np.arange(n)
        n_wand = self._wand_frames_mm.shape[1]
        if frame < len(self._wand_frames_mm):
            return np.arange(n_wand)
        return np.arange(n_wand, n)

    def wing_state(self, t_s: float) -> tuple[np.ndarray, WingPose]:
        """(z_mm (12,) trailing-edge displacements, wing pose) at time t_s."""
        if self.name == "static":
            return np.zeros(self.layout.n_stations), BASELINE_POSE
        station = np.arange(1, self.layout.n_stations + 1)
        z = MORPH_AMPLITUDE_MM * np.sin(MORPH_OMEGA_RAD_S * t_s + station * np.pi / 6.0)
        return z, MORPH_MOTION.pose_at(t_s)

    def positions_mm(self, times_s: np.ndarray) -> np.ndarray:
        """(n_t,) times [s] -> (n_t, n_markers, 3) world positions [mm]."""
        times_s = np.asarray(times_s, dtype=np.float64).reshape(-1)
        if self.kind == "bodies":
            return self.bodies.positions_mm(times_s)
        if self.kind == "wing":
            return np.stack([marker_positions_world(self.layout, *self.wing_state(t))
                             for t in times_s])
        # wand: linear motion through each frame's position at the frame's velocity
        # (held still after the last wand frame); the ground square never moves
        frames = self._wand_frames_mm
        k = np.clip(np.rint(times_s * self.fps).astype(np.int64), 0, len(frames) - 1)
        nxt = np.minimum(k + 1, len(frames) - 1)
        prv = np.maximum(k - 1, 0)
        span = np.maximum(nxt - prv, 1)[:, None, None] / self.fps
        velocity = (frames[nxt] - frames[prv]) / span
        dt = np.clip(times_s - k / self.fps, -0.5 / self.fps, 0.5 / self.fps)
        wand = frames[k] + dt[:, None, None] * velocity
        if not self.ground_frames:
            return wand
        ground = np.broadcast_to(self.layout.body_mm, (len(times_s), 3, 3))
        return np.concatenate([wand, ground], axis=1)

    def normals_world(self, t_s: float, frame: int) -> np.ndarray | None:
        """(k, 3) emission axes of the markers lit in `frame` at t_s; None for isotropic
        (wand) LEDs and the bodies' markers. The ground square's LEDs face down, at the
        cameras."""
        if self.kind == "bodies":
            return None
        if self.kind == "wing":
            return led_normals_world(self.layout, self.wing_state(t_s)[1])
        if frame < len(self._wand_frames_mm):
            return None
        return np.tile([0.0, 0.0, -1.0], (len(self.layout), 1))


def make_motion_scenario(name: str, n_frames: int, fps: float, seed: int,
                         wand_offsets_mm=WAND_OFFSETS_MM,
                         ground_frames: int = 0, n_bodies: int = 4) -> MotionScenario:
    """The built-in scenarios: static wing, morphing + vibrating wing, waved wand
    (then, for `ground_frames` frames, the ground square alone, as when a rig's world
    frame is set after wanding)."""
    if name not in MOTION_SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; choose one of"
                          f" {', '.join(MOTION_SCENARIOS)}")
    if name == "wand":
        rng = np.random.default_rng([int(seed), 0x3A7D])
        frames = wand_frames(int(n_frames), rng, offsets_mm=wand_offsets_mm,
                             frame_rate_hz=float(fps))
        names = ("ground_origin", "ground_x", "ground_y")
        square = MarkerLayout(names=names, body_mm=ground_square_markers(),
                              roles=("body",) * 3, stations=(0, 0, 0), modules=(0, 0, 0),
                              body_frame_markers=names, name="ground square (world frame)")
        markers = tuple(f"wand_{i}" for i in range(frames.shape[1]))
        if ground_frames:
            markers += names
        return MotionScenario(name, square, markers, "wand", float(fps), frames, int(ground_frames))
    if ground_frames:
        raise ConfigError(f"--ground-frames {ground_frames}: the ground square is recorded"
                          " with --scenario wand only")
    if name == "bodies":
        scene = make_body_scene(n_bodies, n_frames, fps, seed)
        return MotionScenario(name, None, scene.marker_names, "bodies", float(fps), bodies=scene)
    layout = default_layout()
    return MotionScenario(name, layout, layout.names, "wing", float(fps))


MORPH_DESCRIPTION = (
    f"z_i(t) = {MORPH_AMPLITUDE_MM} sin({MORPH_OMEGA_RAD_S} t + i pi / 6) mm; wing"
    f" pitch {MORPH_MOTION.pitch_amplitude_deg} deg at"
    f" {MORPH_MOTION.pitch_frequency_hz} Hz, heave {MORPH_MOTION.heave_amplitude_mm}"
    f" mm at {MORPH_MOTION.heave_frequency_hz} Hz about the baseline pose")
