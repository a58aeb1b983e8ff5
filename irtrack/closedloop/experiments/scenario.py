"""The closed-loop scenario: one tracking run of module 2, and its TOML form.

Module 2 (stations 3, 4; 0-based 2, 3) follows A sin(omega t), A = 4 mm, omega in
{3, 6, 9, 12} rad/s (``OMEGAS_RAD_S``), with or without the disturbance of modules 1 and 3
(Sun et al. 2022, Section IV; SPEC.md section 4). ``Scenario`` holds a run's settings (times
in s, amplitude in mm, omega in rad/s, the controller and sensor by name, the seed) and checks
them on construction; ``Scenario.from_toml`` reads them from a TOML file whose keys are the
field names.

Every field is checked on construction (``check_fields``): its type (a number is an int or
a float, never a bool or a string; a name is a string), NaN and inf, its range (no negative
time, amplitude or omega; no run longer than MAX_RUN_S) and, for names, the choices; the
message names the field (and the file, from ``from_toml``), what was expected and what was
found. irtrack-run checks a scenario TOML with the same function before a run starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from irtrack.closedloop.experiments.factories import CONTROLLERS, SENSORS
from irtrack.closedloop.sim.faults import parse_faults
from irtrack.closedloop.sim.vision_sensor import LatencyModel
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import load_toml
from irtrack.records.values import flag, is_number, number

OMEGAS_RAD_S = (3.0, 6.0, 9.0, 12.0)
AMPLITUDE_MM = 4.0
LINK_NYQUIST_RAD_S = round(math.pi * 60.0, 1)  # the 60 Hz link cannot carry a faster reference
MAX_AMPLITUDE_MM = 20.0  # the trailing edge moves a few mm
MAX_RUN_S = 3600.0
CYCLE_MARGIN_S = 0.1  # frames past the end of the steady window's first whole cycle
RENDERS = ("object", "grayscale")
FRAMES = ("auto", "every", "newest")
FIX = "correct the scenario (keys: the fields of irtrack.closedloop.experiments.scenario.Scenario)"
# field -> bounds for irtrack.records.values.number (None allowed where the field's default is None)
NUMBER_FIELDS = {
    "omega_rad_s": {"above": 0, "high": LINK_NYQUIST_RAD_S},
    "amplitude_mm": {"above": 0, "high": MAX_AMPLITUDE_MM},
    "settle_s": {"low": 0, "high": MAX_RUN_S},
    "steady_cycles": {"integer": True, "low": 1, "high": 10_000},
    "steady_min_s": {"low": 0, "high": MAX_RUN_S},
    "duration_s": {"above": 0, "high": MAX_RUN_S},
    "disturbance_on_s": {"low": 0},
    "seed": {"integer": True, "low": 0},
    "setup_seed": {"integer": True, "low": 0},
    "dark_at_s": {"low": 0},
}
OPTIONAL_FIELDS = ("duration_s", "setup_seed")
TEXT_FIELDS = ("calibration", "dark_camera")  # any string ("" = none)


def check_fields(values: dict, where: str, known=None) -> dict:
    """The scenario fields in `values` checked -> the same dict with numbers as float / int.

    where: what the message names first (a file, or "scenario"); known: the field names, to
    refuse an unknown key (None: no such check). Raises ConfigError, one line naming the
    field, what was expected, what was found and the fix.
    """
    out = dict(values)
    for key, value in values.items():
        at = f"{where}: {key}"
        if known is not None and key not in known:
            raise ConfigError(f"{where}: unknown scenario key {key!r}; expected one of"
                              f" {sorted(known)}")
        if key in NUMBER_FIELDS:
            if not (value is None and key in OPTIONAL_FIELDS):
                out[key] = number(value, at, **NUMBER_FIELDS[key], error=ConfigError, fix=FIX)
        elif key == "disturbance_off_s":
            if not (is_number(value) and value >= 0):  # NaN fails too
                raise ConfigError(f"{at}: expected a number >= 0 (inf = never), found"
                                  f" {value!r:.60}; {FIX}")
            out[key] = float(value)
        elif key == "disturbed":
            out[key] = flag(value, at, error=ConfigError, fix=FIX)
        elif key == "controller":
            _name(value, at, CONTROLLERS, "controller")
        elif key == "sensor":
            _name(value, at, SENSORS, "sensor")
        elif key == "render":
            _name(value, at, RENDERS, "render")
        elif key == "frames":
            _name(value, at, FRAMES, "frames")
        elif key == "latency_model" and not isinstance(value, str):
            raise ConfigError(f"{at}: latency_model must be 'paper', 'fixed:MS' or 'measured',"
                              f" found {value!r:.60}")
        elif key in TEXT_FIELDS and not isinstance(value, str):
            raise ConfigError(f"{at}: expected a string, found {value!r:.60}; {FIX}")
        elif key == "faults" and (isinstance(value, str) or not isinstance(value, list | tuple)
                                  or not all(isinstance(f, str) for f in value)):
            raise ConfigError(f"{at}: expected a list of NAME[:PARAM]@START[+DURATION] strings,"
                              f" found {value!r:.60}; {FIX}")
    return out


def _name(value, at: str, choices, what: str) -> None:
    if not isinstance(value, str):
        raise ConfigError(f"{at}: expected a string, found {value!r:.60}; {FIX}")
    if value not in choices:
        raise ConfigError(f"{at}: unknown {what} {value!r}; expected one of {sorted(choices)}")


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
    # faults of the run, "NAME[:PARAM]@START[+DURATION]" each (sim.faults), seeded by seed
    faults: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        names = [f.name for f in fields(self)]
        checked = check_fields({n: getattr(self, n) for n in names}, "scenario")
        for name in names:
            object.__setattr__(self, name, checked[name])
        object.__setattr__(self, "faults", tuple(self.faults))
        parse_faults(self.faults)
        LatencyModel.parse(self.latency_model)
        if self.total_s > MAX_RUN_S:
            raise ConfigError(f"settle_s + steady_cycles periods make a {self.total_s:.0f} s run;"
                              f" keep it <= {MAX_RUN_S:g} s (or set duration_s)")
        cycle_s = 2 * math.pi / self.omega_rad_s
        # W_b and L_b are measured over the whole reference cycles (phase 2 pi k to 2 pi (k + 1))
        # of the steady window [settle_s, end): it must hold one, and a few frames more
        whole_end_s = cycle_s * (math.floor(self.settle_s / cycle_s) + 2)
        if self.total_s < whole_end_s + CYCLE_MARGIN_S:
            given = (f"duration_s {self.duration_s:g}" if self.duration_s is not None else
                     f"settle_s + steady periods ({self.total_s:.2f} s)")
            raise ConfigError(
                f"{given} must cover settle_s {self.settle_s:g} and then one whole reference"
                f" cycle ({cycle_s:.2f} s at omega {self.omega_rad_s:g} rad/s, phase 2 pi k to"
                f" 2 pi (k + 1): it ends at {whole_end_s:.2f} s), where W_b and L_b are"
                f" measured; set duration_s (irtrack-run --duration-s) to"
                f" {math.ceil(whole_end_s + CYCLE_MARGIN_S):d} or more"
            )

    @classmethod
    def from_toml(cls, path, **overrides) -> Scenario:
        """Read a scenario TOML (keys = the field names) with `overrides` over its values;
        an unknown key or a bad value raises ConfigError naming the file and the key."""
        doc = load_toml(path, "scenario file", ConfigError, fix="pass an existing TOML")
        doc = check_fields(doc, str(path), known={f.name for f in fields(cls)})
        doc.update(overrides)
        try:
            return cls(**doc)
        except ConfigError as exc:  # between fields (or faults): still this file's
            raise ConfigError(f"{path}: {exc}") from None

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
