"""The closed-loop scenario: one tracking run of module 2, and its TOML form.

Module 2 (stations 3, 4; 0-based 2, 3) follows A sin(omega t), A = 4 mm, omega in
{3, 6, 9, 12} rad/s (``OMEGAS_RAD_S``), with or without the disturbance of modules 1 and 3
(Sun et al. 2022, Section IV; SPEC.md section 4). ``Scenario`` holds a run's settings (times
in s, amplitude in mm, omega in rad/s, the controller and sensor by name, the seed) and checks
them on construction; ``Scenario.from_toml`` reads them from a TOML file whose keys are the
field names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from irtrack.closedloop.factories import CONTROLLERS, SENSORS
from irtrack.closedloop.faults import parse_faults
from irtrack.closedloop.vision_sensor import LatencyModel
from irtrack.errors import ConfigError
from irtrack.files import load_toml

OMEGAS_RAD_S = (3.0, 6.0, 9.0, 12.0)
AMPLITUDE_MM = 4.0


@dataclass(frozen=True)
class Scenario:
    """One tracking run. Times in s; the steady window is [settle_s, end)."""

    controller: str = "imndi"
    omega_rad_s: float = 3.0
    disturbed: bool = False
    amplitude_mm: float = AMPLITUDE_MM
    settle_s: float = 6.0
    steady_cycles: int = 4
    steady_min_s: float = 4.0
    duration_s: float | None = None  # default: settle_s + max(steady_cycles T, steady_min_s)
    disturbance_on_s: float = 4.0
    disturbance_off_s: float = math.inf
    sensor: str = "model"
    seed: int = 0  # noise, exploration and the per-run draws
    # the experiment's set-up (rig calibration, identification), shared by the runs of one
    # replicate of a grid; None = seed (a single run sets itself up)
    setup_seed: int | None = None
    # vision sensor only (factories.make_vision_sensor): rendering; the tracker's calibration
    # ("" = irtrack's own from rendered wand frames, "true" = the true rig, else a file); the
    # host processing time ("paper" = drawn from 5-7 ms, "fixed:MS", "measured" = the host's
    # own time, not reproducible); a camera going dark at a time
    render: str = "object"
    frames: str = "auto"  # frames the host measures: every | newest | auto (vision: newest)
    calibration: str = ""
    latency_model: str = "paper"
    dark_camera: str = ""
    dark_at_s: float = 0.0
    # faults of the run, "NAME[:PARAM]@START[+DURATION]" each (closedloop.faults), seeded by seed
    faults: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.faults, str) or not all(isinstance(f, str) for f in self.faults):
            raise ConfigError(f"faults must be a list of NAME[:PARAM]@START[+DURATION] strings,"
                              f" found {self.faults!r}")
        object.__setattr__(self, "faults", tuple(self.faults))
        parse_faults(self.faults)
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                f"unknown controller '{self.controller}'; expected one of {sorted(CONTROLLERS)}"
            )
        if self.sensor not in SENSORS:
            raise ConfigError(f"unknown sensor '{self.sensor}'; expected one of {sorted(SENSORS)}")
        if not isinstance(self.latency_model, str):
            raise ConfigError(f"latency_model must be 'paper', 'fixed:MS' or 'measured', found"
                              f" {self.latency_model!r}")
        LatencyModel.parse(self.latency_model)
        if not self.omega_rad_s > 0:
            raise ConfigError(f"omega_rad_s must be > 0, found {self.omega_rad_s}")
        if not self.amplitude_mm > 0:
            raise ConfigError(f"amplitude_mm must be > 0, found {self.amplitude_mm}")
        cycle_s = 2 * math.pi / self.omega_rad_s
        if self.duration_s is not None and self.duration_s < self.settle_s + cycle_s:
            raise ConfigError(
                f"duration_s {self.duration_s:g} must cover settle_s {self.settle_s:g} plus one "
                f"reference cycle ({cycle_s:.2f} s at omega {self.omega_rad_s:g} rad/s), where "
                f"W_b and L_b are measured; use --duration-s "
                f"{math.ceil(self.settle_s + cycle_s):d} or more"
            )

    @classmethod
    def from_toml(cls, path, **overrides) -> Scenario:
        """Read a scenario TOML (keys = the field names); an unknown key raises ConfigError
        naming it."""
        doc = load_toml(path, "scenario file", ConfigError, fix="pass an existing TOML")
        names = {f.name for f in fields(cls)}
        for key in doc:
            if key not in names:
                raise ConfigError(
                    f"{path}: unknown scenario key '{key}'; expected one of {sorted(names)}"
                )
        doc.update(overrides)
        return cls(**doc)

    @property
    def setup(self) -> int:
        """Seed of the set-up: calibration of the rig and identification of the plant."""
        return self.seed if self.setup_seed is None else int(self.setup_seed)

    @property
    def total_s(self) -> float:
        """Run length, s: duration_s, else settle_s + max(steady_cycles periods, steady_min_s)."""
        if self.duration_s is not None:
            return float(self.duration_s)
        period = 2 * math.pi / self.omega_rad_s
        return self.settle_s + max(self.steady_cycles * period, self.steady_min_s)
