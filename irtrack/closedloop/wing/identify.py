"""Identification of the whole wing through the run's sensor, before any loop is closed.

As closedloop.identification does for module 2, measured through the sensor (never read from
the plant's state), with identification.SweepRecorder holding each command and averaging the
last camera frames:

- the static map z = K u + c, K (12, 12) mm/deg, c (12,) mm, fitted (controller
  fit_static_map) to a sweep of all twelve servos at once: SWEEP_POINTS command vectors, each
  servo's values a shuffled grid over -20..20 deg (a Latin hypercube, the same design on every
  run), visited in order and back, so that the skin's coupling between modules is in K;
- the play width (12,) deg of every servo from an up/down staircase of all servos together
  and K (controller estimate_backlash_width).

``wing_identification(scenario, params)`` caches the result per plant and set-up (a real
experiment identifies once before its runs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller import estimate_backlash_width, fit_static_map
from irtrack.closedloop.experiments.cases import setup_scenario
from irtrack.closedloop.experiments.factories import SENSORS
from irtrack.closedloop.experiments.identification import (
    STAIRCASE_ANGLES_DEG,
    Identification,
    SweepRecorder,
)
from irtrack.closedloop.sim.loop import one_blas_thread
from irtrack.records.errors import ConfigError
from synthetic_data.plant import N_STATIONS, PlantParams

SWEEP_POINTS = 60
SWEEP_RANGE_DEG = 20.0
DESIGN_SEED = 2025  # the sweep's design: a property of the method, not of a run
ALL_STATIONS = tuple(range(N_STATIONS))


@dataclass(frozen=True)
class WingIdentification:
    """What the whole-wing controllers are given, identified through ``sensor``.

    static_gain_mm_per_deg (12, 12) K and offset_mm (12,) c of z = K u + c; backlash_deg
    (12,) play at each servo; sweep_rms_mm: RMS residual of the static fit, mm.
    """

    sensor: str
    static_gain_mm_per_deg: np.ndarray
    offset_mm: np.ndarray
    backlash_deg: np.ndarray
    sweep_rms_mm: float

    def module(self, k: int) -> Identification:
        """Module k's own 2 x 2 block of K, its offsets and plays (a decentralised view)."""
        i = slice(2 * k, 2 * k + 2)
        return Identification(self.sensor, self.static_gain_mm_per_deg[i, i].copy(),
                              self.offset_mm[i].copy(), self.backlash_deg[i].copy())

    def as_dict(self) -> dict:
        return {"sensor": self.sensor,
                "static_gain_mm_per_deg": self.static_gain_mm_per_deg.tolist(),
                "offset_mm": self.offset_mm.tolist(),
                "backlash_deg": self.backlash_deg.tolist(),
                "sweep_rms_mm": self.sweep_rms_mm}


def sweep_design(n_points: int = SWEEP_POINTS, range_deg: float = SWEEP_RANGE_DEG
                 ) -> np.ndarray:
    """(n_points, 12) command vectors, deg: each servo's column a shuffled uniform grid."""
    rng = np.random.default_rng(DESIGN_SEED)
    grid = np.linspace(-range_deg, range_deg, n_points)
    return np.column_stack([rng.permutation(grid) for _ in range(N_STATIONS)])


def identify_wing(params: PlantParams, sensor, sensor_name: str, settle_s: float = 0.5,
                  frames_per_point: int = 12) -> WingIdentification:
    """Static map and backlash widths of all twelve servos, measured through ``sensor``."""
    rec = SweepRecorder(params, sensor, settle_s, frames_per_point)
    design = sweep_design()
    u_sweep = np.concatenate([design, design[::-1]])
    z_sweep = np.array([rec.steady_z(u, ALL_STATIONS) for u in u_sweep])
    k, c = fit_static_map(u_sweep, z_sweep)
    ok = np.all(np.isfinite(z_sweep), axis=1)
    residual = z_sweep[ok] - (u_sweep[ok] @ k.T + c)
    branches = []
    for seq in (STAIRCASE_ANGLES_DEG, STAIRCASE_ANGLES_DEG[::-1]):
        branches.append(np.array([rec.steady_z(np.full(N_STATIONS, a), ALL_STATIONS)
                                  for a in seq]))
    if not (np.isfinite(branches[0]).all() and np.isfinite(branches[1]).all()):
        raise ConfigError(f"the {sensor_name} sensor measured nothing at some staircase step;"
                          " check the rig sees the whole trailing edge")
    steps = np.repeat(STAIRCASE_ANGLES_DEG[:, None], N_STATIONS, axis=1)
    backlash = estimate_backlash_width(steps, branches[0], steps, branches[1][::-1], k)
    return WingIdentification(sensor_name, k, c, np.asarray(backlash, dtype=float),
                              float(np.sqrt(np.mean(residual**2))))


_IDENTIFIED: dict[tuple, WingIdentification] = {}


def wing_identification(scenario, params: PlantParams) -> WingIdentification:
    """The identification of the scenario's set-up through a fresh sensor of its kind (cached
    per plant and set-up)."""
    setup = setup_scenario(scenario)
    key = (params, setup)
    if key not in _IDENTIFIED:
        with one_blas_thread():
            _IDENTIFIED[key] = identify_wing(params, SENSORS[setup.sensor](setup, params),
                                             setup.sensor)
    return _IDENTIFIED[key]
