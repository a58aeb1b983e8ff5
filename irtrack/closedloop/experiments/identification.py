"""Identification of module 2 through the run's sensor (Sun et al. 2022, Section IV).

What a real experiment identifies before it closes the loop, measured through the same
sensor (vision: rendered frames -> detection -> reconstruction; or the measurement model),
never read from the plant's state:

- ``identify(params, sensor, sensor_name)`` -> Identification: the FF static map K (2, 2)
  mm/deg, c (2,) mm fitted to a static sweep of module 2 (every pair of -20..20 deg in
  10 deg steps, raster order and back, so each point is approached from both sides of the
  backlash), and the play width (2,) deg of its servos from an up/down staircase and K. At
  each command the plant settles for ``settle_s`` and the measurements of the last
  ``frames_per_point`` camera frames are averaged (NaN frames dropped).
- ``run_identification(...)`` -> IdentificationResult: the open-loop run (20 deg servo
  input, angular frequency swept 0.2 pi .. 4 pi rad/s, RLS of the extended incremental model
  switched on at 1.5 s) with its one-step prediction error per 60 Hz sample, mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller import IncrementalModel, estimate_backlash_width, fit_static_map, rms_error
from irtrack.closedloop.sim.loop import (
    CONTROLLED,
    N_STATIONS,
    LoopConfig,
    ModelSensor,
    Sensor,
    run_loop,
)
from irtrack.records.errors import ConfigError
from synthetic_data.plant import MorphingPlant, PlantParams

SWEEP_ANGLES_DEG = np.linspace(-20.0, 20.0, 5)  # static map: 25 command pairs
STAIRCASE_ANGLES_DEG = np.linspace(-20.0, 20.0, 9)  # backlash: both servos together
FIRST_FRAME = 10_000_000  # frame numbers of the identification recording (apart from the run's)


@dataclass(frozen=True)
class Identification:
    """What the controllers are given, identified through ``sensor``.

    static_gain_mm_per_deg: (2, 2) K of z = K u + c (module 2's stations, servo angles).
    offset_mm: (2,) c. backlash_deg: (2,) play width at each servo.
    """

    sensor: str
    static_gain_mm_per_deg: np.ndarray
    offset_mm: np.ndarray
    backlash_deg: np.ndarray

    def as_dict(self) -> dict:
        return {"sensor": self.sensor,
                "static_gain_mm_per_deg": self.static_gain_mm_per_deg.tolist(),
                "offset_mm": self.offset_mm.tolist(),
                "backlash_deg": self.backlash_deg.tolist()}


class SweepRecorder:
    """Holds commands on the plant and averages what the sensor measures at the end."""

    def __init__(self, params: PlantParams, sensor: Sensor, settle_s: float,
                 frames_per_point: int):
        self.plant = MorphingPlant(params)
        self.sensor = sensor
        self.frame_s = 1.0 / sensor.frame_rate_hz
        self.steps_per_frame = max(1, int(round(self.frame_s / self.plant.h)))
        self.n_settle = max(0, int(round(settle_s / self.plant.h))
                            - frames_per_point * self.steps_per_frame)
        self.frames_per_point = frames_per_point
        self.frame = FIRST_FRAME
        self.t_s = 0.0

    def steady_z(self, u_deg: np.ndarray, stations=CONTROLLED) -> np.ndarray:
        """Hold u (12,) deg; the mean measured z (12,) mm over the last frames in which
        ``stations`` were all measured (NaN if none)."""
        if self.n_settle:
            self.plant.advance(u_deg, self.n_settle)
            self.t_s += self.n_settle * self.plant.h
        z = []
        for _ in range(self.frames_per_point):
            z_true = self.plant.advance(u_deg, self.steps_per_frame)
            self.t_s += self.steps_per_frame * self.plant.h
            z.append(self.sensor.observe(self.frame, self.t_s, z_true).z_mm)
            self.frame += 1
        z = np.array(z)
        seen = np.all(np.isfinite(z[:, list(stations)]), axis=1)
        return z[seen].mean(axis=0) if seen.any() else np.full(N_STATIONS, np.nan)


def identify(params: PlantParams, sensor: Sensor, sensor_name: str, settle_s: float = 0.5,
             frames_per_point: int = 12) -> Identification:
    """Static map and backlash width of module 2, measured through ``sensor`` (see module
    docstring); the sensor is used as on the real rig, from the plant at rest."""
    rec = SweepRecorder(params, sensor, settle_s, frames_per_point)
    i, j = CONTROLLED
    pairs = [(a, b) for a in SWEEP_ANGLES_DEG for b in SWEEP_ANGLES_DEG]
    u_sweep, z_sweep = [], []
    for a, b in pairs + pairs[::-1]:
        u = np.zeros(N_STATIONS)
        u[i], u[j] = a, b
        z_sweep.append(rec.steady_z(u)[[i, j]])
        u_sweep.append([a, b])
    k, c = fit_static_map(np.array(u_sweep), np.array(z_sweep))
    branches = []
    for seq in (STAIRCASE_ANGLES_DEG, STAIRCASE_ANGLES_DEG[::-1]):
        zs = []
        for a in seq:
            u = np.zeros(N_STATIONS)
            u[i] = u[j] = a
            zs.append(rec.steady_z(u)[[i, j]])
        branches.append(np.array(zs))
    steps = np.column_stack([STAIRCASE_ANGLES_DEG, STAIRCASE_ANGLES_DEG])
    if not (np.all(np.isfinite(branches[0])) and np.all(np.isfinite(branches[1]))):
        raise ConfigError(f"the {sensor_name} sensor measured nothing at some staircase step;"
                          " check the rig sees module 2's trailing edge")
    backlash = estimate_backlash_width(steps, branches[0], steps, branches[1][::-1], k)
    return Identification(sensor_name, k, c, np.asarray(backlash, dtype=float))


@dataclass
class IdentificationResult:
    """Open-loop identification run: per 60 Hz sample (K,): t_s, u_deg (K, 2), y_mm (K, 2),
    prediction error eps_mm (K, 2) (NaN before identification starts)."""

    t_s: np.ndarray
    u_deg: np.ndarray
    y_mm: np.ndarray
    eps_mm: np.ndarray
    identify_on_s: float

    def rms_error_mm(self, t0_s: float, t1_s: float) -> float:
        sel = (self.t_s >= t0_s) & (self.t_s < t1_s)
        return rms_error(np.zeros_like(self.eps_mm[sel]), self.eps_mm[sel])


class _OpenLoop:
    """A loop controller that plays servo(t) open loop and feeds the incremental model."""

    preview_steps = 0
    held = False

    def __init__(self, model: IncrementalModel, servo, identify_on_s: float):
        self.model, self.servo, self.identify_on_s = model, servo, identify_on_s
        self.n = 0
        self.last_eps = np.full(2, np.nan)

    def step(self, y, y_ref, preview=None):
        t = self.n / 60.0
        self.n += 1
        self.last_eps = self.model.observe(y, identify=t >= self.identify_on_s)
        u = self.servo(t)
        self.model.commit_input(u)
        return u


def run_identification(
    params: PlantParams | None = None, duration_s: float = 20.0, amplitude_deg: float = 20.0,
    omega_start: float = 0.2 * math.pi, omega_end: float = 4.0 * math.pi,
    identify_on_s: float = 1.5, window: int = 50, forgetting: float = 0.99995,
    cov0: float = 1e3, seed: int = 0, sensor: Sensor | None = None, frames: str = "every",
) -> IdentificationResult:
    """Sinusoidal servo input of amplitude_deg on both servos of module 2 (the second in
    quadrature), angular frequency swept linearly from omega_start to omega_end; RLS of the
    extended incremental model (paper's N, gamma, Cov0) switched on at identify_on_s.
    sensor: what measures module 2 (default the measurement model, seeded by ``seed``);
    frames: the frames the host measures (loop.LoopConfig.frames)."""
    params = params or PlantParams.from_toml()
    plant = MorphingPlant(params)
    sensor = sensor or ModelSensor(seed=seed)
    model = IncrementalModel(2, 2, window, forgetting, cov0)
    w_rate = (omega_end - omega_start) / duration_s

    def servo(t):
        phase = omega_start * t + 0.5 * w_rate * t * t
        return amplitude_deg * np.array([np.sin(phase), np.cos(phase) - 1.0])

    ctrl = _OpenLoop(model, servo, identify_on_s)
    res = run_loop(plant, sensor, ctrl, lambda t: np.zeros((np.size(t), 2)),
                   LoopConfig(duration_s=duration_s, seed=seed, frames=frames,
                              exposure_s=getattr(sensor, "exposure_s", LoopConfig.exposure_s)))
    return IdentificationResult(res.t_s, res.u_deg[:, list(CONTROLLED)], res.z_measured_mm,
                                res.rls_error_mm, identify_on_s)
