"""The whole wing's scenario: a spanwise shape reference for all 12 stations, and a gust.

Shapes (``SHAPES``), z_ref_i(t) in mm at station i = 0..11, x_i = i / 11 along the span
(root 0, tip 1), A = amplitude_mm, w = omega_rad_s:

- uniform: A sin(w t) on every station (a camber sweep);
- twist:   A (1 - 2 x_i) sin(w t) (a linear spanwise distribution, root and tip opposite);
- wave:    A sin(w t - wave_phase_rad k_i) with k_i the module of station i (a wave
           travelling along the span, neighbouring modules out of phase);
- step:    between two load-alleviation shapes held step_hold_s each, S1 = A/2 (camber up
           over the span) and S2 = A (1/2 - 3/2 x_i) (outboard decambered: the tip down by A),
           each change a raised cosine of step_ramp_s (within the servos' rate).

The references stay within the servos' range: A <= MAX_SHAPE_AMPLITUDE_MM (at 0.2 mm/deg and
the skin's coupling, |u| <= ~20 deg leaves room for the backlash inverse and the gust).

The disturbance (``disturbed``), a gust-like load on the trailing edge (plant.MorphingPlant
load_mm, as the static displacement it would cause): from gust_on_s, 1 - cos gusts of
gust_length_s every gust_period_s, peak gust_mm (0.6 + 0.4 x_i) (stronger outboard), reaching
station i with a spanwise delay gust_sweep_s x_i, plus optional turbulence (first-order
low-pass of white noise, turbulence_hz, standard deviation turbulence_mm, seeded by the run's
seed; off by default: a load far smaller than the servos' play cannot be rejected through
the backlash, README "The whole wing").

``WingScenario.from_toml`` reads the shipped ``whole_wing.toml`` layout (users copy and edit);
every field is checked, an unknown key is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import load_toml
from irtrack.records.values import flag, number, text

N_STATIONS = 12
SHAPES = ("uniform", "twist", "wave", "step")
SENSORS = ("model", "vision")
MAX_SHAPE_AMPLITUDE_MM = 4.0
MAX_RUN_S = 600.0
DEFAULT_TOML = Path(__file__).with_name("whole_wing.toml")
FIX = "correct the whole-wing scenario (layout: irtrack/closedloop/wing/whole_wing.toml)"
STATION_X = np.arange(N_STATIONS) / (N_STATIONS - 1)  # (12,) position along the span, 0..1
STATION_MODULE = np.arange(N_STATIONS) // 2  # (12,) module of each station


@dataclass(frozen=True)
class WingScenario:
    """One whole-wing run. Times in s, displacements in mm, angles in rad."""

    shape: str = "wave"
    disturbed: bool = False
    amplitude_mm: float = 3.0
    omega_rad_s: float = 3.0
    wave_phase_rad: float = math.pi / 3
    step_hold_s: float = 2.0
    step_ramp_s: float = 0.25
    settle_s: float = 5.5
    duration_s: float = 12.0
    gust_on_s: float = 4.0
    gust_period_s: float = 2.5
    gust_length_s: float = 0.5
    gust_mm: float = 1.0
    gust_sweep_s: float = 0.05
    turbulence_mm: float = 0.0
    turbulence_hz: float = 1.5
    sensor: str = "model"
    seed: int = 0
    setup_seed: int | None = None
    # vision only: the sensor's settings (factories.SensorSettings)
    render: str = "object"
    calibration: str = ""
    latency_model: str = "paper"
    dark_camera: str = ""
    dark_at_s: float = 0.0
    faults: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        where = "whole-wing scenario"
        text(self.shape, f"{where}: shape", choices=SHAPES, error=ConfigError, fix=FIX)
        text(self.sensor, f"{where}: sensor", choices=SENSORS, error=ConfigError, fix=FIX)
        flag(self.disturbed, f"{where}: disturbed", error=ConfigError, fix=FIX)
        bounds = {"amplitude_mm": {"above": 0, "high": MAX_SHAPE_AMPLITUDE_MM},
                  "omega_rad_s": {"above": 0, "high": 30.0},
                  "wave_phase_rad": {"low": -math.pi, "high": math.pi},
                  "step_hold_s": {"above": 0, "high": MAX_RUN_S},
                  "step_ramp_s": {"above": 0, "high": MAX_RUN_S},
                  "settle_s": {"low": 0, "high": MAX_RUN_S},
                  "duration_s": {"above": 0, "high": MAX_RUN_S},
                  "gust_on_s": {"low": 0}, "gust_period_s": {"above": 0},
                  "gust_length_s": {"above": 0}, "gust_mm": {"low": 0, "high": 5.0},
                  "gust_sweep_s": {"low": 0, "high": 10.0},
                  "turbulence_mm": {"low": 0, "high": 5.0},
                  "turbulence_hz": {"above": 0, "high": 100.0},
                  "seed": {"integer": True, "low": 0}, "dark_at_s": {"low": 0}}
        for name, b in bounds.items():
            object.__setattr__(self, name, number(getattr(self, name), f"{where}: {name}", **b,
                                                  error=ConfigError, fix=FIX))
        if self.setup_seed is not None:
            number(self.setup_seed, f"{where}: setup_seed", integer=True, low=0,
                   error=ConfigError, fix=FIX)
        if self.gust_length_s > self.gust_period_s:
            raise ConfigError(f"{where}: gust_length_s {self.gust_length_s:g} is longer than"
                              f" gust_period_s {self.gust_period_s:g}; {FIX}")
        if self.step_ramp_s > self.step_hold_s:
            raise ConfigError(f"{where}: step_ramp_s {self.step_ramp_s:g} is longer than"
                              f" step_hold_s {self.step_hold_s:g}; {FIX}")
        if self.duration_s < self.settle_s + 1.0:
            raise ConfigError(f"{where}: duration_s {self.duration_s:g} leaves less than 1 s"
                              f" after settle_s {self.settle_s:g} to measure; {FIX}")
        object.__setattr__(self, "faults", tuple(self.faults))

    @classmethod
    def from_toml(cls, path=DEFAULT_TOML, **overrides) -> WingScenario:
        """The scenario of a TOML file (keys: the field names) with ``overrides`` over it."""
        doc = load_toml(path, "whole-wing scenario", ConfigError,
                        fix="pass an existing TOML (layout: irtrack/closedloop/wing/"
                        "whole_wing.toml)")
        known = {f.name for f in fields(cls)}
        for key in doc:
            if key not in known:
                raise ConfigError(f"{path}: unknown whole-wing scenario key {key!r}; expected"
                                  f" one of {sorted(known)}")
        doc.update(overrides)
        try:
            return cls(**doc)
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{path}: {exc}") from None

    def with_(self, **changes) -> WingScenario:
        return replace(self, **changes)

    @property
    def setup(self) -> int:
        """Seed of the set-up (calibration, identification), shared by a replicate's runs."""
        return self.seed if self.setup_seed is None else int(self.setup_seed)

    @property
    def total_s(self) -> float:
        return float(self.duration_s)

    def reference(self, t_s) -> np.ndarray:
        """z_ref (k, 12) mm at times t_s (k,) s (see the module docstring)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))[:, None]
        a, w, x = self.amplitude_mm, self.omega_rad_s, STATION_X[None, :]
        if self.shape == "uniform":
            return a * np.sin(w * t) * np.ones_like(x)
        if self.shape == "twist":
            return a * (1.0 - 2.0 * x) * np.sin(w * t)
        if self.shape == "wave":
            return a * np.sin(w * t - self.wave_phase_rad * STATION_MODULE[None, :])
        s1 = 0.5 * a * np.ones_like(x)
        s2 = a * (0.5 - 1.5 * x)
        return s1 + (s2 - s1) * self._step_blend(t)

    def _step_blend(self, t: np.ndarray) -> np.ndarray:
        """0 on S1, 1 on S2: holds of step_hold_s, raised-cosine ramps of step_ramp_s."""
        hold, ramp = self.step_hold_s, self.step_ramp_s
        phase = np.mod(t, 2.0 * hold)
        rise = np.clip(phase / ramp, 0.0, 1.0)
        fall = np.clip((phase - hold) / ramp, 0.0, 1.0)
        level = np.where(phase < hold, rise, 1.0 - fall)
        return 0.5 - 0.5 * np.cos(np.pi * level)


class WingGust:
    """The scenario's load on the trailing edge: ``load_mm(t_s) -> (12,)`` mm (zero when the
    scenario is undisturbed); the turbulence is drawn once for the run, on a 1 kHz grid."""

    GRID_HZ = 1000.0

    def __init__(self, scenario: WingScenario, seed: int) -> None:
        self.s = scenario
        n = int(math.ceil(scenario.total_s * self.GRID_HZ)) + 2
        rng = np.random.default_rng(seed)
        a = math.exp(-2.0 * math.pi * scenario.turbulence_hz / self.GRID_HZ)
        white = rng.normal(0.0, scenario.turbulence_mm * math.sqrt(1.0 - a * a),
                           (n, N_STATIONS))
        start = rng.normal(0.0, scenario.turbulence_mm, N_STATIONS)  # stationary from t = 0
        # x[k] = a x[k-1] + white[k]: stationary standard deviation turbulence_mm
        self._turbulence, _ = lfilter([1.0], [1.0, -a], white, axis=0, zi=(a * start)[None, :])

    def load_mm(self, t_s: float) -> np.ndarray:
        s = self.s
        if not s.disturbed or t_s < s.gust_on_s:
            return np.zeros(N_STATIONS)
        tau = t_s - s.gust_on_s - s.gust_sweep_s * STATION_X  # (12,) time since gusts began
        phase = np.mod(tau, s.gust_period_s)
        pulse = np.where((tau >= 0) & (phase < s.gust_length_s),
                         0.5 - 0.5 * np.cos(2.0 * np.pi * phase / s.gust_length_s), 0.0)
        k = min(int(t_s * self.GRID_HZ), len(self._turbulence) - 1)
        return s.gust_mm * (0.6 + 0.4 * STATION_X) * pulse + self._turbulence[k]


class GustPlant:
    """A plant (synthetic_data.plant.MorphingPlant) with the gust's load applied: ``advance``
    sets load_mm every ``chunk_steps`` fine steps from the plant's own time; the rest is the
    plant's."""

    def __init__(self, plant, gust: WingGust, chunk_steps: int = 5) -> None:
        self.plant, self.gust, self.chunk_steps = plant, gust, int(chunk_steps)

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def advance(self, u_cmd_deg, n_steps: int, out=None):
        done, z = 0, self.plant.z_mm.copy()
        while done < n_steps:
            n = min(self.chunk_steps, n_steps - done)
            self.plant.load_mm = self.gust.load_mm(self.plant.t_s + 0.5 * n * self.plant.h)
            z = self.plant.advance(u_cmd_deg, n, None if out is None else out[done:done + n])
            done += n
        return z
