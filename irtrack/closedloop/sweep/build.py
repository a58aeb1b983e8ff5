"""What a run is made of: the plant and the sensor from a campaign's parameters.

``plant_and_sensor(parameters)`` takes {name: value} of campaign.PARAMETERS (the nominal plant,
synthetic_data/plant.toml, for the rest) and gives (PlantParams, SensorSettings), both
validated; ``probe_controller(factory, options)`` builds a controller once so that a
campaign's options are checked when it is loaded, not in the middle of a sweep.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields, replace

import numpy as np

from irtrack.closedloop.experiments.factories import CONTROLLERS
from irtrack.closedloop.experiments.identification import Identification
from irtrack.closedloop.sim.loop import CONTROLLED, ModelSensor
from irtrack.records.errors import ConfigError
from synthetic_data.plant import N_STATIONS, PlantParams

COUPLINGS = ("coupling", "neighbour_coupling", "neighbour_coupling_far")


@dataclass(frozen=True)
class SensorSettings:
    """The measurement model's settings (loop.ModelSensor): noise mm, latency and jitter s.
    Defaults: those of factories.make_model_sensor, so that a campaign's model-sensor run is
    the run of ``irtrack-run --sensor model``."""

    noise_mm: float = 0.05
    latency_s: float = 0.006
    jitter_s: float = 0.0005

    def sensor(self, seed: int) -> ModelSensor:
        """The sensor of a run or set-up seed (its noise seeded apart from the loop's)."""
        return ModelSensor(noise_mm=self.noise_mm, latency_s=self.latency_s,
                           jitter_s=self.jitter_s, seed=seed + 7919)


@functools.lru_cache(maxsize=1)
def nominal_plant() -> PlantParams:
    return PlantParams.from_toml()


def plant_and_sensor(parameters: dict) -> tuple[PlantParams, SensorSettings]:
    """(PlantParams, SensorSettings) of campaign parameters; ConfigError names a bad value."""
    nominal = nominal_plant()
    plant_fields = {f.name for f in fields(PlantParams)}
    over = {k: float(v) for k, v in parameters.items() if k in plant_fields}
    if "backlash_deg" in parameters:
        over["backlash_width_deg"] = float(parameters["backlash_deg"])
    scale = float(parameters.get("coupling_scale", 1.0))
    if scale < 0:
        raise ConfigError(f"coupling_scale must be >= 0, found {scale}")
    for name in COUPLINGS:
        over[name] = scale * over.get(name, getattr(nominal, name))
    params = replace(nominal, **over)
    per_servo = {2: parameters.get("backlash_ch3_deg"), 3: parameters.get("backlash_ch4_deg")}
    if any(v is not None for v in per_servo.values()):
        widths = [params.backlash_width_deg] * N_STATIONS
        for station, width in per_servo.items():
            if width is not None:
                widths[station] = float(width)
        params = replace(params, backlash_widths_deg=tuple(widths))
    settings = SensorSettings(
        noise_mm=float(parameters.get("noise_mm", SensorSettings.noise_mm)),
        latency_s=1e-3 * float(parameters.get("delay_ms", 1e3 * SensorSettings.latency_s)))
    settings.sensor(0)  # checks noise >= 0 and latency >= jitter
    return params, settings


def plant_columns(params: PlantParams, settings: SensorSettings | None) -> dict[str, float]:
    """The plant and sensor columns of a row (backlash_deg: mean play of module 2's servos)."""
    play = params.backlash_per_servo_deg()[list(CONTROLLED)]
    cols = {"backlash_deg": float(np.mean(play)), "backlash_ch3_deg": float(play[0]),
            "backlash_ch4_deg": float(play[1])}
    for f in fields(PlantParams):
        if f.name not in ("backlash_width_deg", "backlash_widths_deg", "rate_hz"):
            cols[f.name] = float(getattr(params, f.name))
    cols["delay_ms"] = 1e3 * settings.latency_s if settings else float("nan")
    cols["noise_mm"] = settings.noise_mm if settings else float("nan")
    return cols


def probe_controller(factory: str, options: dict):
    """Build controller ``factory`` with ``options`` on the nominal plant (raises TypeError or
    ValueError when an option is not accepted)."""
    gain = 0.2 * np.array([[1.0, 0.2], [0.2, 1.0]])
    ident = Identification("model", gain, np.zeros(2), np.array([6.0, 6.0]))
    return CONTROLLERS[factory](nominal_plant(), ident, 0, **options)
