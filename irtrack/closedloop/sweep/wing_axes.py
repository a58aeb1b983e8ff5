"""A whole-wing campaign: a campaign whose [axes] has ``shape`` (wing.scenario.SHAPES).

Its runs are those of ``irtrack-run --whole-wing``: every station under the whole wing's
controllers (wing.controllers.WING_CONTROLLERS), a WingScenario built from the campaign's
[scenario] (WingScenario fields) and the run's shape, omega, disturbance, sensor and seeds.
The seed of a run is ``wing_seed``: with one omega, the seed ``irtrack-run --whole-wing
--table`` gives the same replicate, shape and disturbance (r * 1000 + 10 shape index +
disturbed), so that a campaign's row reproduces the table's run. [controllers.NAME] variants
name a whole-wing controller and its factory's options (e.g. ``controller = "multivariable"``,
``du_penalty = 0.03``, ``backlash = {backlash_source = "plan", backlash_scale = 0.6}``), each
probed on a nominal identification when the campaign loads. What the module-2 campaigns have
and a whole-wing one refuses: a fault axis, the model sensor's delay_ms and noise_mm (the
whole wing's sensor is factories.make_model_sensor's).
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
    if "fault" in axes:
        raise fail("the fault axis runs module 2's fault campaign; a whole-wing campaign (a"
                   " shape axis) cannot have it: drop it")
    variants = doc.get("controllers", {})
    check_wing_variants(variants, fail)
    for v in axes["controller"]:
        if v not in WING_CONTROLLERS and v not in variants:
            raise fail(f"[axes] controller '{v}' is neither a whole-wing controller"
                       f" ({', '.join(WING_CONTROLLERS)}) nor a [controllers.NAME] variant")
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


def check_wing_variants(variants: dict, fail) -> None:
    """Raise fail(message) unless each [controllers.NAME] names a whole-wing controller and
    options its factory accepts (built once on a nominal identification: 0.2 mm/deg, 6 deg)."""
    import numpy as np

    from irtrack.closedloop.wing.controllers import WING_CONTROLLERS
    from irtrack.closedloop.wing.identify import WingIdentification
    from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

    ident = WingIdentification("model", 0.2 * np.eye(12), np.zeros(12), np.full(12, 6.0), 0.0)
    for label, table in variants.items():
        if label in WING_CONTROLLERS:
            raise fail(f"[controllers.{label}] shadows the whole-wing controller '{label}';"
                       " rename it")
        if not isinstance(table, dict) or table.get("controller") not in WING_CONTROLLERS:
            raise fail(f"[controllers.{label}] needs controller = one of"
                       f" {', '.join(WING_CONTROLLERS)}")
        options = {k: v for k, v in table.items() if k != "controller"}
        try:
            WING_CONTROLLERS[table["controller"]](PlantParams.from_toml(STRONG_SKIN_TOML),
                                                  ident, 0, **options)
        except (TypeError, ValueError, ConfigError) as exc:
            raise fail(f"[controllers.{label}] options {options} not accepted by"
                       f" {table['controller']} ({exc}); fix or drop them") from None
