"""A campaign: a set of closed-loop runs, each named by its index and key, and its TOML form.

A campaign TOML (built-in ones in ``campaigns/``; every key is checked on load and a bad one
is one ConfigError naming it and the fix):

    name = "robustness"                 # the campaign's name (a column of every row)
    description = "..."
    replicates = 1                      # seeds per cell (replicate r = first_replicate + ...)
    first_replicate = 0
    [scenario]                          # Scenario fields shared by every run (settle_s, ...)
    [axes]                              # lists, full factorial
    controller = ["ff", "imndi", "paper-500"]   # factory names or labels of [controllers]
    omega_rad_s = [3.0, 9.0]
    disturbed = [false, true]
    sensor = ["model"]
    backlash_deg = [4.0, 8.0]           # any parameter of PARAMETERS as a list
    shape = ["twist", "wave"]           # the whole wing's references: a whole-wing campaign
                                        # (sweep.wing_axes: its controllers, seeds, refusals)
    fault = "all"                       # vision only: the nominal run and each fault (below)
    [plant]                             # parameters fixed for every run
    [draws]                             # n seeded random plants, each parameter uniform in
    n = 100                             # [low, high]; draw i depends on (seed, i) only
    seed = 1
    servo_natural_frequency_hz = [4.0, 10.0]
    [controllers.paper-500]             # a named variant: a factory and its options
    controller = "imndi-paper"
    host_rate_hz = 500

The fault axis lists fault SPECs as ``irtrack-run --fault`` takes them (NAME[:PARAM]@START
[+DURATION]), names of the fault campaign as ``irtrack-run --faults`` takes them (e.g.
"led-dead", placed as that campaign places them), or is "all" (fault_campaign.campaign_faults:
every fault of ``irtrack-run --faults all``); the nominal run (fault "none") is always its first
value, since every fault is measured against it. A campaign with a fault axis runs
fault_campaign.run_fault (vision in the loop) and has the fault campaign's columns
(task.columns).

Runs, in index order: draw (or none) x replicate x sensor x plant axes x omega x disturbed x
controller x fault. The seed of a run, 1_000_000 draw + 1000 r + 10 (omega index) + disturbed,
and its set-up seed (identification), 1000 draw + r, are shared by the controllers, faults and
plant-axis values of a cell, so that they are compared on the same noise (with no draws: the
seeds of ``irtrack-run --table``). A run is a function of (campaign, index) alone
(task.run_task).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from irtrack.closedloop.sweep.wing_axes import check_wing, is_wing, wing_scenario, wing_seed
from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import load_toml

# This module imports the closed loop (factories, scenario, plant) only to validate or build a
# run, so that a finished sweep is recognised without loading it (cli.sweep's resume check).

BUILTIN_DIR = Path(__file__).with_name("campaigns")
TOP_KEYS = ("name", "description", "replicates", "first_replicate", "scenario", "axes", "plant",
            "draws", "controllers")
RUN_AXES = ("controller", "omega_rad_s", "disturbed", "sensor", "fault", "shape")
PER_RUN = ("controller", "omega_rad_s", "disturbed", "sensor", "seed", "setup_seed")
MODEL_SENSOR_ONLY = ("delay_ms", "noise_mm")
# the scalar fields of synthetic_data.plant.PlantParams a campaign may set (rate_hz is fixed)
PLANT_FIELDS = ("servo_natural_frequency_hz", "servo_damping", "servo_rate_limit_deg_s",
                "servo_limit_deg", "servo_deadband_deg", "backlash_width_deg", "gain_mm_per_deg",
                "coupling", "stiffening", "mode_frequency_hz", "mode_damping",
                "neighbour_coupling", "neighbour_coupling_far")
# the parameters a campaign may set, vary or draw, and what they mean
PARAMETERS = {
    **{name: f"plant {name} (synthetic_data/plant.py)" for name in PLANT_FIELDS},
    "backlash_deg": "play of every servo, deg",
    "backlash_ch3_deg": "play of servo 3 (station z3, module 2), deg",
    "backlash_ch4_deg": "play of servo 4 (station z4, module 2), deg",
    "coupling_scale": "factor on the TRIC coupling and both skin couplings",
    "delay_ms": "model sensor: exposure midpoint to host, ms (default 6)",
    "noise_mm": "model sensor: measurement noise, mm standard deviation (default 0.05)",
}
MAX_REPLICATES, MAX_OMEGAS, MAX_DRAWS = 1000, 99, 2000
NO_FAULT = "none"  # the fault axis's nominal run


@dataclass(frozen=True)
class Run:
    """One run of a campaign: what task.run_task needs, all derived from (campaign, index)."""

    index: int
    key: str  # readable and unique: draw, replicate, sensor, plant axes, omega, disturbed,
    #           controller, fault (when the campaign has a fault axis)
    cell: str  # the key without the controller and fault: the runs compared with one another
    plant: str  # the plant part of the key: draw and plant-axis values
    controller: str  # label (factory name or variant)
    factory: str  # CONTROLLERS name
    options: tuple  # ((name, value), ...) controller options
    omega_rad_s: float
    disturbed: bool
    sensor: str
    seed: int
    setup_seed: int
    replicate: int
    draw: int  # -1: no draws
    parameters: tuple  # ((name, value), ...) of PARAMETERS: fixed, axes and the draw
    fault: str | None = None  # the fault spec; None: no fault (the nominal run, or no axis)
    shape: str | None = None  # a whole-wing campaign's reference (wing_axes); None: module 2


def _fail(source: str, message: str) -> ConfigError:
    return ConfigError(f"campaign {source}: {message}")


@dataclass(frozen=True)
class Campaign:
    """A validated campaign (see the module docstring); ``doc`` is its TOML content."""

    name: str
    source: str
    doc: dict

    @classmethod
    def from_doc(cls, doc: dict, source: str) -> Campaign:
        doc = copy.deepcopy(doc)  # the campaign owns its settings
        _validate(doc, source)
        return cls(str(doc["name"]), source, doc)

    @property
    def fingerprint(self) -> str:
        """sha256 of the canonical campaign: a results file of another campaign is refused."""
        return fingerprint(self.doc)

    # -- the run list ---------------------------------------------------------------------
    @property
    def _draws(self) -> dict:
        return self.doc.get("draws", {})

    @property
    def _plant_axes(self) -> list[str]:
        return sorted(k for k in self.doc["axes"] if k not in RUN_AXES)

    @property
    def has_faults(self) -> bool:
        """True for a campaign with a fault axis (fault_campaign.run_fault's runs and rows)."""
        return "fault" in self.doc["axes"]

    @property
    def is_wing(self) -> bool:
        """True for a whole-wing campaign (a shape axis: wing_axes, wing_rows)."""
        return is_wing(self.doc)

    @property
    def faults(self) -> list[str]:
        """The fault axis's specs, the nominal run (NO_FAULT) first; [] without the axis."""
        return fault_values(self.doc) if self.has_faults else []

    def _levels(self) -> list[tuple[int, list]]:
        """(size, values) of each nested level, outermost first."""
        axes, n_draws = self.doc["axes"], int(self._draws.get("n", 0))
        reps = int(self.doc.get("replicates", 1))
        levels = [list(range(n_draws)) or [-1], list(range(reps)), axes.get("sensor", ["model"])]
        levels += [axes[k] for k in self._plant_axes]
        levels += [list(enumerate(axes["omega_rad_s"])), axes.get("shape", [None]),
                   axes.get("disturbed", [False]),
                   axes["controller"], self.faults or [NO_FAULT]]
        return [(len(v), v) for v in levels]

    @property
    def n_runs(self) -> int:
        return count_runs(self.doc)

    def run(self, index: int) -> Run:
        """The run of this index (0 <= index < n_runs)."""
        if not 0 <= index < self.n_runs:
            raise _fail(self.source, f"run index {index} out of range 0..{self.n_runs - 1}")
        picks, rest = [], index
        for size, values in reversed(self._levels()):
            rest, i = divmod(rest, size)
            picks.append(values[i])
        draw, rep, sensor, *plant_values, (wi, omega), shape, disturbed, label, fault = reversed(
            picks)
        r = int(self.doc.get("first_replicate", 0)) + rep
        d = max(draw, 0)
        seed = 1_000_000 * d + (wing_seed(r, wi, shape, disturbed) if shape else
                                1000 * r + 10 * wi + int(disturbed))
        params = dict(self.doc.get("plant", {}))
        params.update(zip(self._plant_axes, plant_values, strict=True))
        if draw >= 0:
            params.update(draw_plant(self._draws, draw))
        variant = self.doc.get("controllers", {}).get(label)
        factory = variant["controller"] if variant else label
        options = tuple(sorted((k, v) for k, v in (variant or {}).items() if k != "controller"))
        plant_key = " ".join(([f"draw={draw}"] if draw >= 0 else [])
                             + [f"{k}={v:.12g}" for k, v in zip(self._plant_axes, plant_values,
                                                                strict=True)])
        cell = " ".join(x for x in (f"rep={r}", f"sensor={sensor}", plant_key,
                                    f"omega={omega:.12g}", shape and f"shape={shape}",
                                    f"disturbed={int(disturbed)}") if x)
        key = f"{cell} controller={label}" + (f" fault={fault}" if self.has_faults else "")
        return Run(index=index, key=key, cell=cell,
                   plant=plant_key or "nominal", controller=label, factory=factory,
                   options=options, omega_rad_s=float(omega), disturbed=bool(disturbed),
                   sensor=sensor, seed=seed, setup_seed=1000 * d + r, replicate=r, draw=draw,
                   parameters=tuple(sorted((k, float(v)) for k, v in params.items())),
                   fault=None if fault == NO_FAULT else fault, shape=shape)

    def scenario(self, run: Run):
        """The Scenario of a run: the campaign's [scenario] with the run's own settings (not
        its fault: fault_campaign.run_fault adds it, as it does for irtrack-run --faults)."""
        from irtrack.closedloop.experiments.scenario import Scenario

        if run.shape:
            return wing_scenario(self.doc.get("scenario", {}), run.shape, run.omega_rad_s,
                                 run.disturbed, run.sensor, run.seed, run.setup_seed)
        return Scenario(**self.doc.get("scenario", {}), controller=run.factory,
                        omega_rad_s=run.omega_rad_s, disturbed=run.disturbed, sensor=run.sensor,
                        seed=run.seed, setup_seed=run.setup_seed)


ROW_FORMAT = 2  # how runs are keyed and seeded: part of the fingerprint


def fingerprint(doc: dict) -> str:
    """sha256 of a campaign document (canonical JSON) and of ROW_FORMAT; with a fault axis, of
    its specs too (what "all" or a campaign name stands for is the fault campaign's code)."""
    content = [ROW_FORMAT, doc]
    if "fault" in doc.get("axes", {}):
        content.append(fault_values(doc))
    text = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def count_runs(doc: dict) -> int:
    """Runs of a campaign document (validated or not: raises on a malformed one)."""
    axes = doc["axes"]
    n = max(int(doc.get("draws", {}).get("n", 0)), 1) * int(doc.get("replicates", 1))
    n *= len(axes.get("sensor", ["model"])) * len(axes.get("disturbed", [False]))
    n *= len(fault_values(doc)) if "fault" in axes else 1
    return n * math.prod(len(v) for k, v in axes.items()
                         if k not in ("sensor", "disturbed", "fault"))


def fault_values(doc: dict) -> list[str]:
    """The fault axis of a campaign document as specs, NO_FAULT first (see the module doc):
    "all", or a list of SPECs, fault campaign names and "all"; ConfigError on a bad entry."""
    from irtrack.closedloop.experiments.fault_campaign import campaign_faults
    from irtrack.closedloop.experiments.scenario import Scenario
    from irtrack.closedloop.sim.faults import parse_fault

    entries = doc["axes"]["fault"]
    entries = [entries] if isinstance(entries, str) else entries
    if not isinstance(entries, list) or not entries or not all(isinstance(e, str)
                                                                for e in entries):
        raise ConfigError(f"fault must be \"all\" or a non-empty list of fault specs, found"
                          f" {doc['axes']['fault']!r}")
    base = Scenario(**doc.get("scenario", {}), omega_rad_s=float(doc["axes"]["omega_rad_s"][0]))
    specs = []
    for e in entries:
        if e in (NO_FAULT, "nominal"):
            raise ConfigError(f"fault {e!r}: the nominal run is the first run of every fault "
                              "axis; drop it")
        if e == "all":
            specs += campaign_faults(base)
        elif "@" in e:
            specs.append(parse_fault(e).spec)
        else:
            specs += campaign_faults(base, [e])
    twice = sorted({s for s in specs if specs.count(s) > 1})
    if twice:
        raise ConfigError(f"fault lists {', '.join(twice)} twice (\"all\" holds every fault of"
                          " the campaign); list each once")
    return [NO_FAULT, *specs]


def draw_plant(draws: dict, i: int) -> dict[str, float]:
    """Plant draw i: each drawn parameter uniform in its [low, high], from seed (seed, i)."""
    rng = np.random.default_rng([int(draws["seed"]), int(i)])
    return {k: float(rng.uniform(*draws[k])) for k in sorted(draws) if k not in ("n", "seed")}


def load_doc(name_or_path: str | Path) -> tuple[dict, str]:
    """(TOML document, source name) of a built-in campaign or a campaign file, unvalidated."""
    text = str(name_or_path)
    builtin = BUILTIN_DIR / f"{text}.toml"
    if "/" not in text and not text.endswith(".toml") and builtin.is_file():
        path = builtin
    else:
        path = Path(text)
        if not path.is_file() and not path.suffix:
            raise ConfigError(f"campaign {text!r} is neither a built-in "
                              f"({', '.join(builtin_names())}) nor a TOML file; give one of "
                              "those names or a path")
    doc = load_toml(path, "campaign file", ConfigError,
                    fix=f"give a built-in campaign ({', '.join(builtin_names())}) or a TOML file")
    return doc, text


def load_campaign(name_or_path: str | Path) -> Campaign:
    """A built-in campaign by name (``builtin_names()``) or a campaign TOML file, validated."""
    doc, source = load_doc(name_or_path)
    return Campaign.from_doc(doc, source)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


# -- validation -----------------------------------------------------------------------------
def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _validate(doc: dict, src: str) -> None:

    for key in doc:
        if key not in TOP_KEYS:
            raise _fail(src, f"unknown key '{key}'; expected one of {', '.join(TOP_KEYS)}")
    if not isinstance(doc.get("name"), str) or not doc["name"]:
        raise _fail(src, "needs name = \"...\" (the campaign's name, a column of every row)")
    for key, lo, hi in (("replicates", 1, MAX_REPLICATES), ("first_replicate", 0, 10**6)):
        v = doc.get(key, lo)
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            raise _fail(src, f"{key} must be an integer in {lo}..{hi}, found {v!r}")
    for key in ("scenario", "axes", "plant", "draws", "controllers"):
        if not isinstance(doc.get(key, {}), dict):
            raise _fail(src, f"[{key}] must be a table, found {doc[key]!r}")
    axes = doc.get("axes", {})
    for key in ("controller", "omega_rad_s"):
        if key not in axes:
            raise _fail(src, f"[axes] needs {key} = [...]")
    if is_wing(doc):
        check_wing(doc, lambda message: _fail(src, message), MODEL_SENSOR_ONLY)
    else:
        _validate_controllers(doc.get("controllers", {}), src)
    for key, values in axes.items():
        if key not in ("fault", "shape"):
            _validate_axis(key, values, doc, src)
    seen = {}
    for table in ("axes", "plant", "draws"):
        for key in doc.get(table, {}):
            if key in PARAMETERS and key in seen:
                raise _fail(src, f"parameter '{key}' is set in both [{seen[key]}] and [{table}];"
                            " keep it in one")
            seen[key] = table
    for key, value in doc.get("plant", {}).items():
        if key not in PARAMETERS:
            raise _fail(src, f"[plant] unknown parameter '{key}'; expected one of "
                        f"{', '.join(sorted(PARAMETERS))}")
        if not _is_number(value):
            raise _fail(src, f"[plant] {key} must be a number, found {value!r}")
    _validate_draws(doc.get("draws", {}), src)
    sensors = axes.get("sensor", ["model"])
    if any(s != "model" for s in sensors) and any(k in seen for k in MODEL_SENSOR_ONLY):
        raise _fail(src, f"{' and '.join(k for k in MODEL_SENSOR_ONLY if k in seen)} apply to the "
                    "model sensor only; drop them or use sensor = [\"model\"]")
    if not is_wing(doc):
        _validate_scenario(doc, src)
    _validate_parameter_values(doc, src)
    if "fault" in axes:
        _validate_fault_axis(doc, src)


def _validate_fault_axis(doc: dict, src: str) -> None:
    """The fault axis's entries (fault_values) name faults of the vision sensor's rig and wing,
    each given once; the campaign runs vision."""
    from irtrack.closedloop.sim.faults import check_faults, parse_faults
    from synthetic_data.smartx_rig import default_rig
    from synthetic_data.wing import default_layout

    if doc["axes"].get("sensor") != ["vision"]:
        raise _fail(src, "[axes] fault runs the fault campaign, vision in the loop: set "
                    "sensor = [\"vision\"]")
    try:
        specs = fault_values(doc)[1:]
        check_faults(parse_faults(specs), default_rig().names, default_layout().names)
    except ConfigError as exc:  # the fault parser's words are irtrack-run's (--fault ...)
        message = str(exc).removeprefix("--faults ").removeprefix("--fault ")
        raise _fail(src, f"[axes] fault {message.removeprefix('fault ')}") from None


def _validate_parameter_values(doc: dict, src: str) -> None:
    """Every plant and sensor the campaign can make is valid: each axis value, and the draws'
    lows and highs, on top of [plant]."""
    from irtrack.closedloop.sweep.build import plant_and_sensor

    base = dict(doc.get("plant", {}))
    trials = [dict(base, **{k: v}) for k, vs in doc["axes"].items() if k in PARAMETERS
              for v in vs]
    draws = {k: v for k, v in doc.get("draws", {}).items() if k not in ("n", "seed")}
    trials += [dict(base, **{k: r[0] for k, r in draws.items()}),
               dict(base, **{k: r[1] for k, r in draws.items()})]
    for trial in trials:
        try:
            plant_and_sensor(trial)
        except ConfigError as exc:
            raise _fail(src, f"{exc}; change the value in [plant], [axes] or [draws]") from None


def _validate_axis(key: str, values, doc: dict, src: str) -> None:
    from irtrack.closedloop.experiments.factories import CONTROLLERS, SENSORS

    if not isinstance(values, list) or not values:
        raise _fail(src, f"[axes] {key} must be a non-empty list, found {values!r}")
    if len(set(map(repr, values))) != len(values):
        raise _fail(src, f"[axes] {key} lists a value twice: {values!r}")
    if key == "controller":  # a whole-wing campaign's: wing_axes.check_wing
        known = set(CONTROLLERS) | set(doc.get("controllers", {}))
        for v in values:
            if v not in known and not is_wing(doc):
                raise _fail(src, f"[axes] controller '{v}' is neither a controller "
                            f"({', '.join(sorted(CONTROLLERS))}) nor a [controllers.NAME] variant")
    elif key == "sensor":
        for v in values:
            if v not in SENSORS or v == "natnet":
                raise _fail(src, f"[axes] sensor '{v}': expected model or vision")
    elif key == "disturbed":
        if not all(isinstance(v, bool) for v in values):
            raise _fail(src, f"[axes] disturbed must list true / false, found {values!r}")
    elif key == "omega_rad_s":
        if len(values) > MAX_OMEGAS or not all(_is_number(v) and 0 < v <= 188.4 for v in values):
            raise _fail(src, f"[axes] omega_rad_s: up to {MAX_OMEGAS} numbers in (0, 188.4] rad/s,"
                        f" found {values!r}")
    elif key in PARAMETERS:
        if not all(_is_number(v) for v in values):
            raise _fail(src, f"[axes] {key} must list numbers, found {values!r}")
    else:
        raise _fail(src, f"[axes] unknown axis '{key}'; expected {', '.join(RUN_AXES)} or a "
                    f"parameter: {', '.join(sorted(PARAMETERS))}")


def _validate_draws(draws: dict, src: str) -> None:
    if not draws:
        return
    n, seed = draws.get("n"), draws.get("seed")
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_DRAWS:
        raise _fail(src, f"[draws] n must be an integer in 1..{MAX_DRAWS}, found {n!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _fail(src, f"[draws] needs seed = an integer >= 0, found {seed!r}")
    for key, rng in draws.items():
        if key in ("n", "seed"):
            continue
        if key not in PARAMETERS:
            raise _fail(src, f"[draws] unknown parameter '{key}'; expected one of "
                        f"{', '.join(sorted(PARAMETERS))}")
        if (not isinstance(rng, list) or len(rng) != 2 or not all(map(_is_number, rng))
                or rng[0] > rng[1]):
            raise _fail(src, f"[draws] {key} must be [low, high] with low <= high, found {rng!r}")


def _validate_controllers(variants: dict, src: str) -> None:
    from irtrack.closedloop.experiments.factories import CONTROLLERS
    from irtrack.closedloop.sweep.build import probe_controller

    for label, table in variants.items():
        if label in CONTROLLERS:
            raise _fail(src, f"[controllers.{label}] shadows the controller '{label}'; rename it")
        if not isinstance(table, dict) or table.get("controller") not in CONTROLLERS:
            raise _fail(src, f"[controllers.{label}] needs controller = one of "
                        f"{', '.join(sorted(CONTROLLERS))}")
        options = {k: v for k, v in table.items() if k != "controller"}
        try:
            probe_controller(table["controller"], options)
        except (TypeError, ValueError) as exc:
            raise _fail(src, f"[controllers.{label}] options {options} not accepted by "
                        f"{table['controller']} ({exc}); fix or drop them") from None


def _validate_scenario(doc: dict, src: str) -> None:
    from irtrack.closedloop.experiments.scenario import Scenario

    names = {f.name for f in fields(Scenario)} - set(PER_RUN)
    for key in doc.get("scenario", {}):
        if key not in names:
            raise _fail(src, f"[scenario] unknown or per-run key '{key}'; expected one of "
                        f"{', '.join(sorted(names))} (controller, omega, disturbed and sensor "
                        "are [axes])")
    for omega in doc["axes"]["omega_rad_s"]:
        try:
            Scenario(**doc.get("scenario", {}), omega_rad_s=float(omega))
        except (ConfigError, TypeError) as exc:
            raise _fail(src, f"[scenario] at omega {omega:g}: {exc}") from None


def describe(campaign: Campaign) -> str:
    """One line: name, runs, axes sizes."""
    axes = campaign.doc["axes"]
    parts = [f"{k} {len(campaign.faults) if k == 'fault' else len(v)}" for k, v in axes.items()]
    draws = campaign.doc.get("draws", {}).get("n")
    if draws:
        parts.append(f"plant draws {draws}")
    reps = campaign.doc.get("replicates", 1)
    parts.append(f"seeds {reps}")
    return f"{campaign.name}: {campaign.n_runs} runs ({', '.join(parts)})"

