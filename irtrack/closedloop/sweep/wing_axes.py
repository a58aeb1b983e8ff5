"""A whole-wing campaign: a campaign whose [axes] has ``shape`` (wing.scenario.SHAPES).

Its runs are those of ``irtrack-run --whole-wing``: every station under the whole wing's
controllers (wing.controllers.WING_CONTROLLERS), a WingScenario built from the campaign's
[scenario] (WingScenario fields) and the run's shape, omega, disturbance, sensor and seeds.
The seed of a run is ``wing_seed``: with one omega, the seed ``irtrack-run --whole-wing
--table`` gives the same replicate, shape and disturbance (r * 1000 + 10 shape index +
disturbed), so that a campaign's row reproduces the table's run. What the module-2 campaigns
have and a whole-wing one refuses: a fault axis, [controllers] variants, the model sensor's
delay_ms and noise_mm (the whole wing's sensor is factories.make_model_sensor's).
"""

from __future__ import annotations

from dataclasses import fields

from irtrack.records.errors import ConfigError

MAX_WING_OMEGAS = 24  # 10 (4 omega index + shape index) + disturbed stays below 1000
SHAPE_AXIS = "shape"


def is_wing(doc: dict) -> bool:
    """True for a campaign document with a shape axis."""
    return SHAPE_AXIS in doc.get("axes", {})


def wing_seed(replicate: int, omega_index: int, shape: str, disturbed: bool) -> int:
    """The run's seed (module docstring)."""
    from irtrack.closedloop.wing.scenario import SHAPES

    return 1000 * replicate + 10 * (len(SHAPES) * omega_index + SHAPES.index(shape)) + int(
        disturbed)


def wing_scenario(scenario: dict, shape: str, omega_rad_s: float, disturbed: bool,
                  sensor: str, seed: int, setup_seed: int):
    """The WingScenario of a run."""
    from irtrack.closedloop.wing.scenario import WingScenario

    return WingScenario(**scenario, shape=shape, omega_rad_s=omega_rad_s, disturbed=disturbed,
                        sensor=sensor, seed=seed, setup_seed=setup_seed)


def check_wing(doc: dict, fail, model_sensor_only: tuple[str, ...]) -> None:
    """Raise fail(message) (a ConfigError) on what a whole-wing campaign cannot run."""
    from irtrack.closedloop.wing.controllers import WING_CONTROLLERS
    from irtrack.closedloop.wing.scenario import SHAPES, WingScenario

    axes = doc["axes"]
    shapes = axes[SHAPE_AXIS]
    if (not isinstance(shapes, list) or not shapes or len(set(map(str, shapes))) != len(shapes)
            or not all(s in SHAPES for s in shapes)):
        raise fail(f"[axes] shape must list distinct shapes of {', '.join(SHAPES)}, found"
                   f" {shapes!r}")
    for key, why in (("fault", "the fault axis runs module 2's fault campaign"),
                     ("controllers", "[controllers] variants are module 2's factories")):
        if key in axes or key in doc:
            raise fail(f"{why}; a whole-wing campaign (a shape axis) cannot have it: drop it")
    for v in axes["controller"]:
        if v not in WING_CONTROLLERS:
            raise fail(f"[axes] controller '{v}' is not a whole-wing controller"
                       f" ({', '.join(WING_CONTROLLERS)})")
    if len(axes["omega_rad_s"]) > MAX_WING_OMEGAS:
        raise fail(f"[axes] omega_rad_s: a whole-wing campaign takes up to {MAX_WING_OMEGAS}")
    given = [k for t in ("axes", "plant", "draws") for k in doc.get(t, {})]
    extra = [k for k in model_sensor_only if k in given]
    if extra:
        raise fail(f"{' and '.join(extra)} set the module-2 campaigns' sensor; the whole wing"
                   " runs factories.make_model_sensor's: drop them")
    per_run = {"shape", "omega_rad_s", "disturbed", "sensor", "seed", "setup_seed"}
    names = {f.name for f in fields(WingScenario)} - per_run
    for key in doc.get("scenario", {}):
        if key not in names:
            raise fail(f"[scenario] unknown or per-run key '{key}' of a whole-wing campaign;"
                       f" expected one of {', '.join(sorted(names))}")
    for omega in axes["omega_rad_s"]:
        try:
            wing_scenario(doc.get("scenario", {}), shapes[0], float(omega), False, "model", 0, 0)
        except (ConfigError, TypeError) as exc:
            raise fail(f"[scenario] at omega {omega:g}: {exc}") from None
