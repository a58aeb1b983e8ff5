"""Identification of module 2 from the plant (Sun et al. 2022, Section IV; SPEC.md section 4).

- ``identified_static_map(params)`` -> K (2, 2) mm/deg, c (2,) mm: the FF map, fitted to the
  plant's static sweep of the controlled stations;
- ``identified_backlash_deg(params)`` -> (2,) deg: the play of module 2's servos, from the
  plant's up/down staircase and K;
- ``run_identification(...)`` -> IdentificationResult: the open-loop run (20 deg servo input,
  angular frequency swept 0.2 pi .. 4 pi rad/s, RLS of the extended incremental model switched
  on at 1.5 s) with its one-step prediction error per 60 Hz sample, mm.

The two static figures are cached per PlantParams (they are identified once per plant).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from controller import IncrementalModel, estimate_backlash_width, fit_static_map, rms_error
from irtrack.closedloop.loop import CONTROLLED, LoopConfig, ModelSensor, run_loop
from synthetic_data.plant import MorphingPlant, PlantParams, hysteresis_sweep, static_sweep


@functools.lru_cache(maxsize=8)
def identified_static_map(params: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """K (2, 2) mm/deg and c (2,) mm of module 2 from the plant's static sweep."""
    u, z = static_sweep(params, CONTROLLED)
    return fit_static_map(u, z)


@functools.lru_cache(maxsize=8)
def identified_backlash_deg(params: PlantParams) -> np.ndarray:
    """Play width (2,) deg of module 2's servos from the up/down staircase of the plant."""
    k, _ = identified_static_map(params)
    return estimate_backlash_width(*hysteresis_sweep(params, CONTROLLED), k)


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
    cov0: float = 1e3, seed: int = 0,
) -> IdentificationResult:
    """Sinusoidal servo input of amplitude_deg on both servos of module 2 (the second in
    quadrature), angular frequency swept linearly from omega_start to omega_end; RLS of the
    extended incremental model (paper's N, gamma, Cov0) switched on at identify_on_s."""
    params = params or PlantParams.from_toml()
    plant = MorphingPlant(params)
    sensor = ModelSensor(seed=seed)
    model = IncrementalModel(2, 2, window, forgetting, cov0)
    w_rate = (omega_end - omega_start) / duration_s

    def servo(t):
        phase = omega_start * t + 0.5 * w_rate * t * t
        return amplitude_deg * np.array([np.sin(phase), np.cos(phase) - 1.0])

    ctrl = _OpenLoop(model, servo, identify_on_s)
    res = run_loop(plant, sensor, ctrl, lambda t: np.zeros((np.size(t), 2)),
                   LoopConfig(duration_s=duration_s, seed=seed))
    return IdentificationResult(res.t_s, res.u_deg[:, list(CONTROLLED)], res.z_measured_mm,
                                res.rls_error_mm, identify_on_s)
