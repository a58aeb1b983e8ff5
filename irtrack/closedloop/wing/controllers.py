"""The whole wing's controllers by name: all twelve servos on all twelve stations.

``WING_CONTROLLERS``: name -> make(params, ident: WingIdentification, seed) -> a controller
stepping y (12,) mm, y_ref (12,) mm, ref_preview (H+1, 12) -> u (12,) deg:

- ff: the static 12 x 12 map inverted (factories.make_ff on the whole wing's K, c);
- decentralised: six copies of the recommended single-module IM-NDI (factories.make_imndi:
  receding horizon on its own online model, FF warm-up from its module's 2 x 2 block, the
  adjacent stations of the neighbouring modules as measured outputs, backlash inverse), each
  blind to the others' commands: the coupling is its disturbance;
- multivariable: one horizon IM-NDI law on the banded 12 x 12 model
  (controller.multivariable), FF warm-up from the whole map, the same backlash inverse;
- pid: PID on every station's error through the whole map's inverse as decoupler
  (factories.make_pid);
- decentralised-tuned: the decentralised loops with the multivariable law's own settings
  (MULTIVARIABLE_HORIZON, MULTIVARIABLE_BACKLASH): a control, so that the table tells what
  the coupling buys apart from what the settings buy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from controller import FeedForward, HorizonConfig
from controller.decentralised import Decentralised
from controller.multivariable import MultivariableImndiController
from irtrack.closedloop.experiments.factories import (
    PLAY_ONLY_DEFAULTS,
    make_ff,
    make_imndi,
    make_pid,
    rate_limited,
    servo_limits,
)
from irtrack.closedloop.wing.identify import WingIdentification
from synthetic_data.plant import N_MODULES, PlantParams

WING_CONTROLLER_LABELS = {
    "ff": "FF (static 12x12 map from a sweep of all servos measured through the sensor)",
    "decentralised": "decentralised IM-NDI: six single-module laws (irtrack-run's imndi, "
    "neighbour stations measured), each blind to the others' commands",
    "multivariable": "multivariable IM-NDI: one receding-horizon law (H=8, increment penalty "
    "0.06, 0.08 where the reference moves, increments <= 2 deg per sample) on a 12x12 "
    "incremental model banded by neighbouring modules (one RLS per module on its neighbours' "
    "stations and servos, N=10), FF warm-up, "
    "backlash inverse on the play state (0.8 of the identified play, reversals > 0.5 deg, "
    "half the law's retreat kept while held, each crossing overdriven to 2x the jump for one "
    "sample when the law moves >= 1.5 deg; where the previewed reference holds still and every "
    "station errs by < 0.15 mm, pushes beyond 0.3 deg and reversals beyond 1.5 deg only)",
    "pid": "PID per station through the static map's inverse (anti-windup)",
    "decentralised-tuned": "the decentralised laws with the multivariable law's increment "
    "penalty, increment limit and backlash inverse (a control for the settings)",
}


# The multivariable law's own settings, tuned on seeds 100-119 (not the table's seeds 0.., nor
# the tests'), model sensor, strong-skin plant; the measurements behind them and what was tried
# without a gain are in the README's "The whole wing".
# - Increment penalty 0.06 mm^2/deg^2: the single-module law's 3e-3 chatters on held shapes;
#   0.08 on the servos whose station's previewed reference moves by 0.05 mm or more over the
#   horizon (HorizonConfig.du_penalty_moving): the twist with the gust 2.12 -> 1.94 x FF's total
#   variation at 80.6 -> 80.4 % over FF, the step with the gust (its gusts come on held shapes)
#   unchanged at 81.3 % (seeds 100-119); 0.1 took the twist with the gust to 80.0 %.
# - Increments limited to 2 deg per sample (0.3 of the servos' rate; FF moves at most 2.3): the
#   larger ones come while the linkage crosses the play, where the law sees no response and its
#   plan winds up until the linkage engages and overshoots.
# - The backlash inverse on the estimated play state (controller.play_inverse), jumping 0.8 of
#   the identified play on reversals beyond 0.5 deg (the single-module law's planned-direction
#   inverse misreads the reversals a gust forces). Each crossing is overdriven (2 x the jump for
#   one sample; in full when the law's increment exceeds the threshold by 1 deg, in proportion
#   below), since the 6 Hz servos otherwise reach the far side late after a gust. While a servo
#   is held, each sample keeps half the law's retreat from the play's output (anti-windup: a
#   held law sees no response and would sum the measurement noise until it crossed the play).
#   Where the previewed reference of a station moves by less than 0.05 mm over the horizon (the
#   step's holds) and every station errs by less than 0.15 mm (no gust under way: it reaches the
#   whole span at once), a push must pass the play's output by 0.3 deg and a reversal by 1.5
#   deg: on the held shape the law's noise and small corrections crossed the play back and
#   forth (the calm step's total variation 4.2 -> 3.3 x FF's on seeds 100-119, at no cost in
#   RMS on the step with or without the gust; the sinusoids never hold still and are unchanged).
MULTIVARIABLE_HORIZON = {"du_penalty": 0.06, "du_penalty_moving": 0.08}
MULTIVARIABLE_DU_MAX_DEG = 2.0
MULTIVARIABLE_BACKLASH = {"backlash_source": "play", "backlash_scale": 0.8,
                          "backlash_threshold_deg": 0.5, "backlash_overdrive": 2.0,
                          "backlash_overdrive_full_deg": 1.0, "backlash_retreat_keep": 0.5,
                          "backlash_still_mm": 0.05, "backlash_still_error_mm": 0.15,
                          "backlash_still_deadband_deg": 0.3, "backlash_still_threshold_deg": 1.5}


def neighbour_stations(k: int) -> tuple[int, ...]:
    """The stations of the neighbouring modules next to module k (0-based)."""
    out = []
    if k > 0:
        out.append(2 * k - 1)
    if k < N_MODULES - 1:
        out.append(2 * k + 2)
    return tuple(out)


def make_decentralised(params: PlantParams, ident: WingIdentification, seed: int,
                       **overrides) -> Decentralised:
    """Six recommended single-module IM-NDI laws; module k's exploration seeded by
    (seed, k)."""
    laws, outputs, tracked = [], [], []
    for k in range(N_MODULES):
        nb = neighbour_stations(k)
        laws.append(make_imndi(params, ident.module(k), seed * N_MODULES + k,
                               neighbours=len(nb), **overrides))
        outputs.append((2 * k, 2 * k + 1, *nb))
        tracked.append((2 * k, 2 * k + 1))
    return Decentralised(laws, outputs, tracked, tracked)


def make_decentralised_tuned(params: PlantParams, ident: WingIdentification, seed: int
                             ) -> Decentralised:
    """The six single-module laws with the multivariable law's settings."""
    return make_decentralised(params, ident, seed, du_max_deg=MULTIVARIABLE_DU_MAX_DEG,
                              **MULTIVARIABLE_HORIZON, **MULTIVARIABLE_BACKLASH)


def make_multivariable(params: PlantParams, ident: WingIdentification, seed: int,
                       band: int = 1, output_band: int = 1, backlash: dict | None = None,
                       du_max_deg: float = MULTIVARIABLE_DU_MAX_DEG,
                       module_return_samples: int = 30, **overrides):
    """The multivariable law on the banded model (``band`` modules either side whose servos'
    increments, ``output_band`` whose stations' increments enter each module's regressor; 1:
    the neighbours', which carries the coupling and a spanwise gust forward; tuned with the
    settings below), its increments limited to ``du_max_deg`` per sample (at most the
    servos' own rate), a held module taken back to its reference over
    ``module_return_samples`` samples once seen again, with make_imndi's backlash inverse
    (``backlash``: make_imndi's backlash_* options over MULTIVARIABLE_BACKLASH) and
    HorizonConfig's settings over MULTIVARIABLE_HORIZON (``overrides``)."""
    ff = FeedForward(ident.static_gain_mm_per_deg, ident.offset_mm)
    cfg = replace(HorizonConfig(seed=seed), **{**MULTIVARIABLE_HORIZON, **overrides})
    law = MultivariableImndiController(
        N_MODULES, band, cfg, limits=rate_limited(servo_limits(params), du_max_deg),
        warmup_policy=lambda y, r, prev: ff.command(r), output_band=output_band,
        module_return_samples=module_return_samples)
    return make_imndi(params, ident, seed, law=law, **backlash_options(backlash))


def backlash_options(backlash: dict | None) -> dict:
    """make_imndi's backlash_* options: ``backlash`` over MULTIVARIABLE_BACKLASH, without the
    play inverse's own overdrive and retreat_keep when ``backlash`` names another
    backlash_source."""
    given = backlash or {}
    base = MULTIVARIABLE_BACKLASH
    if given.get("backlash_source", base["backlash_source"]) != "play":
        base = {k: v for k, v in base.items() if k not in PLAY_ONLY_DEFAULTS}
    return {**base, **given}


WING_CONTROLLERS: dict[str, Callable] = {
    "ff": make_ff,
    "decentralised": make_decentralised,
    "multivariable": make_multivariable,
    "pid": make_pid,
    "decentralised-tuned": make_decentralised_tuned,
}
