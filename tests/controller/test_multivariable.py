"""The whole wing's multivariable IM-NDI (controller.multivariable) and its banded RLS model
(controller.banded_rls), against the single-module law and a known linear plant."""

from dataclasses import replace

import numpy as np
import pytest

from controller import ControllerError, HorizonConfig, HorizonImndiController, InputLimits
from controller.banded_rls import BandedIncrementalModel
from controller.decentralised import Decentralised
from controller.multivariable import MultivariableImndiController

N_MOD = 6
P = 2 * N_MOD


class DecoupledPlant:
    """Six modules with no coupling between them: per station a first-order lag of its
    module's two servos, y[t+1] = a y[t] + b (u_own + c u_other) (mm, deg)."""

    def __init__(self, a=0.6, b=0.08, c=0.2):
        self.a, self.b, self.c = a, b, c
        self.y = np.zeros(P)

    def step(self, u):
        other = u.reshape(N_MOD, 2)[:, ::-1].ravel()
        self.y = self.a * self.y + self.b * (u + self.c * other)
        return self.y.copy()


def _reference(k: int) -> np.ndarray:
    """(12,) mm: a different sine per station, so that the warm-up excites every servo."""
    t = k / 60.0
    return 2.0 * np.sin((2.0 + 0.37 * np.arange(P)) * t + 0.5 * np.arange(P))


def _preview(k: int, h: int) -> np.ndarray:
    return np.array([_reference(k + i) for i in range(h + 1)])


@pytest.mark.medium
def test_multivariable_law_reduces_to_the_single_module_law_on_a_decoupled_plant():
    """With band 0 (a module's model sees only its own servos and stations) on a decoupled
    plant, the 12 x 12 law's commands are those of six single-module laws
    (HorizonImndiController, p = m = 2) run side by side, sample by sample, through the warm-up
    and 10 s of closed loop: the normal equations separate by module. Exploration is off so
    that both draw nothing. Tolerance 1e-6 deg (floating-point order only; measured ~1e-12)."""
    cfg = HorizonConfig(exploration_std_deg=0.0, exploration_std_closed_deg=0.0,
                        warmup_samples=120)
    ff_gain = 1.0 / (0.08 * 1.2 / 0.4)  # the static gain's inverse on equal commands, deg/mm

    mv = MultivariableImndiController(N_MOD, band=0, config=cfg, output_band=0,
                                      warmup_policy=lambda y, r, prev: ff_gain * r)
    singles = [HorizonImndiController(2, 2, cfg, warmup_policy=lambda y, r, prev: ff_gain * r)
               for _ in range(N_MOD)]
    dec = Decentralised(singles, [(2 * k, 2 * k + 1) for k in range(N_MOD)],
                        [(2 * k, 2 * k + 1) for k in range(N_MOD)],
                        [(2 * k, 2 * k + 1) for k in range(N_MOD)])
    plants = [DecoupledPlant(), DecoupledPlant()]
    u = [np.zeros(P), np.zeros(P)]
    worst = 0.0
    for k in range(720):
        for i, ctrl in enumerate((mv, dec)):
            y = plants[i].step(u[i])
            u[i] = ctrl.step(y, _reference(k), _preview(k, cfg.horizon))
        worst = max(worst, float(np.max(np.abs(u[0] - u[1]))))
    assert mv.closed
    assert worst < 1e-6, f"commands differ by up to {worst:.3g} deg"
    err = plants[0].y - _reference(719)
    assert np.sqrt(np.mean(err**2)) < 0.2  # and it tracks (a broken law would not)


def _banded_truth(rng, window: int):
    """A stable banded incremental model: per station dy[t+1] = sum over the window of its
    module's two stations' dy and the servos of modules k-1..k+1 (zero elsewhere)."""
    model = BandedIncrementalModel(N_MOD, 1, window, 1.0, 1e3)
    theta = np.zeros_like(model.theta)
    for b in model.blocks:
        n_y = window * 2
        f = rng.normal(0.0, 0.1, (n_y, 2))
        g = rng.normal(0.0, 0.3, (b.rows.size - n_y, 2))
        theta[b.index] = np.vstack([f, g])
    return theta


@pytest.mark.medium
def test_banded_rls_converges_to_the_true_12x12_incremental_model_on_a_linear_plant():
    """Data from a known banded linear incremental model (window 2, every module's rows
    drawn at random, zero outside the band), white-noise inputs, no measurement noise: after
    1500 samples the RLS of each module's block (gamma 1) recovers every entry of the 12 x 12
    Theta to 1e-4 (the prior Cov0 = 1e3 I biases it by ~1e-6; a wrong regressor index or a
    missing block would leave errors ~0.1), and the entries outside the band stay zero."""
    rng = np.random.default_rng(11)
    window = 2
    truth = _banded_truth(rng, window)
    model = BandedIncrementalModel(N_MOD, 1, window, 1.0, 1e3)
    y = np.zeros(P)
    u = np.zeros(P)
    model.observe(y)
    model.commit_input(u)
    for _ in range(1500):
        dy = model.z @ truth  # the plant's next increment from the same regressor
        y = y + dy
        model.observe(y)
        u = u + rng.normal(0.0, 1.0, P)
        model.commit_input(u)
    err = np.abs(model.theta - truth)
    assert err.max() < 1e-4, f"worst entry off by {err.max():.2g}"
    outside = np.ones_like(truth, dtype=bool)
    for b in model.blocks:
        outside[b.index] = False
    assert np.all(model.theta[outside] == 0.0)
    assert model.n_parameters == sum(b.theta.size for b in model.blocks) < truth.size


def test_a_station_seen_again_after_a_gap_is_taken_back_as_a_level():
    """The converged banded model of a known linear plant; station 4 unseen for 30 samples,
    then measured 2 mm off the model's filled-in value (what the plant did unseen). The
    residual is taken as a level: the increment shifted in is the prediction, so Theta moves
    by < 1e-6 (measured 3e-7; the gap's 2 mm read as one sample's increment kicks it by 2e-3)
    and the one-step errors of every station after the return stay < 1e-4 mm (measured 6e-6;
    2 mm otherwise)."""
    rng = np.random.default_rng(12)
    window = 2
    truth = _banded_truth(rng, window)
    model = BandedIncrementalModel(N_MOD, 1, window, 1.0, 1e3)
    y, u = np.zeros(P), np.zeros(P)
    model.observe(y)
    model.commit_input(u)

    def advance(offset_mm: float, hide: bool) -> np.ndarray:
        nonlocal y, u
        y = y + model.z @ truth
        seen = y.copy()
        seen[4] = np.nan if hide else seen[4] + offset_mm
        eps = model.observe(seen)
        u = u + rng.normal(0.0, 1.0, P)
        model.commit_input(u)
        return eps

    for _ in range(1500):
        advance(0.0, False)
    before = model.theta.copy()
    for _ in range(30):
        advance(0.0, True)
    eps = np.array([advance(2.0, False) for _ in range(5)])
    assert model.y_last[4] == pytest.approx(y[4] + 2.0)
    moved = np.abs(model.theta - before).max()
    assert moved < 1e-6, f"Theta moved by {moved:.2g}"
    worst = np.nanmax(np.abs(eps))
    assert worst < 1e-4, f"one-step error after the return {worst:.2g} mm"


def test_forced_responses_by_shifted_impulse_equal_the_full_rollout():
    """The multivariable law's S (one impulse per servo, shifted: block Toeplitz) equals the
    single-module code's rollout of every (step, servo) impulse on the same model, to 1e-10,
    and the free responses agree exactly."""
    rng = np.random.default_rng(3)
    cfg = HorizonConfig()
    mv = MultivariableImndiController(N_MOD, band=1, config=cfg)
    mv.model.theta[:] = _banded_truth(rng, cfg.window)
    mv.model.z[:] = rng.normal(0.0, 0.1, mv.model.n)
    full = HorizonImndiController(P, P, cfg, model=mv.model)
    y = rng.normal(0.0, 1.0, P)
    free_mv, s_mv = mv.predict_responses(y)
    free_full, s_full = full.predict_responses(y)
    np.testing.assert_array_equal(free_mv, free_full)
    np.testing.assert_allclose(s_mv, s_full, rtol=0, atol=1e-10)


def _closed_law(limits: InputLimits) -> MultivariableImndiController:
    """A multivariable law past its warm-up on the decoupled plant."""
    cfg = HorizonConfig(warmup_samples=60, seed=5)
    ctrl = MultivariableImndiController(N_MOD, band=1, config=cfg, limits=limits,
                                        warmup_policy=lambda y, r, prev: 5.0 * r)
    plant, u = DecoupledPlant(), np.zeros(P)
    for k in range(90):
        u = ctrl.step(plant.step(u), _reference(k), _preview(k, cfg.horizon))
    assert ctrl.closed
    return ctrl


@pytest.mark.parametrize("model", ["garbage", "zero effectiveness"])
def test_bounded_inversion_respects_the_servo_range_and_rate(model):
    """A model thrown off (Theta entries of 1e6, or every effectiveness entry zero: an
    ill-conditioned or singular inversion) and measurements far off the reference: every
    command stays finite, within +-20 deg and moves at most 3 deg per sample."""
    limits = InputLimits(-20.0, 20.0, 3.0)
    ctrl = _closed_law(limits)
    rng = np.random.default_rng(8)
    for b in ctrl.model.blocks:
        if model == "garbage":
            b.theta[:] = rng.normal(0.0, 1e6, b.theta.shape)
        else:
            b.theta[2 * ctrl.config.window:] = 0.0
        ctrl.model.theta[b.index] = b.theta
    u_prev = ctrl.u.copy()
    for k in range(120):
        y = rng.normal(0.0, 10.0, P)
        u = ctrl.step(y, _reference(k), _preview(k, ctrl.config.horizon))
        assert np.all(np.isfinite(u))
        assert np.all(np.abs(u) <= 20.0 + 1e-12)
        assert np.all(np.abs(u - u_prev) <= 3.0 + 1e-9)
        u_prev = u


def test_a_hidden_module_is_held_while_the_others_stay_in_closed_loop():
    """Module 2's stations missing for 60 samples after the warm-up: it is held at once
    (module_coast_samples 0), its servos keep their command exactly; the other modules'
    commands keep moving with their references."""
    ctrl = _closed_law(InputLimits())
    plant, u = DecoupledPlant(), ctrl.u.copy()
    held_u = []
    for k in range(90, 150):
        y = plant.step(u)
        y[4:6] = np.nan
        u = ctrl.step(y, _reference(k), _preview(k, ctrl.config.horizon))
        if ctrl.held_modules[2]:
            held_u.append(u.copy())
    assert not ctrl.held
    assert len(held_u) == 60 - ctrl.module_coast_samples
    held_u = np.array(held_u)
    assert np.ptp(held_u[:, 4:6], axis=0).max() == 0.0
    assert np.ptp(held_u[:, [0, 1, 8, 9]], axis=0).min() > 0.5


@pytest.mark.parametrize("lost", ["module 2", "every module"])
def test_a_held_module_seen_again_is_taken_back_over_the_return_samples(lost):
    """Module 2's stations (or every station) missing for 30 samples after the warm-up, then
    seen again 0.5 mm off their reference: module 2 alone is taken back over
    module_return_samples (30) samples, its first target 1/30 of the way from where it is
    measured to the reference, the module's increments at the first sample a small share of
    those taken back at once; after every module was held the wing is taken back at once."""
    stations = slice(4, 6) if lost == "module 2" else slice(0, P)
    first = {}
    for samples in (30, 0):
        ctrl = _closed_law(InputLimits())
        ctrl.module_return_samples = samples
        plant, u = DecoupledPlant(), ctrl.u.copy()
        for k in range(90, 120):
            y = plant.step(u)
            y[stations] = np.nan
            u = ctrl.step(y, _reference(k), _preview(k, ctrl.config.horizon))
        assert ctrl.held_modules[2]
        u_held = u.copy()
        y = plant.step(u)
        y[4:6] = _reference(120)[4:6] + 0.5
        u = ctrl.step(y, _reference(120), _preview(120, ctrl.config.horizon))
        first[samples] = np.abs(u - u_held)[4:6].max()
        returning = ctrl.since_return[2] < ctrl.module_return_samples
        assert returning == (samples == 30 and lost == "module 2"), ctrl.since_return
    if lost == "module 2":
        assert first[30] < 0.25 * first[0], first
    else:
        assert first[30] == first[0], first


def _run_law(cfg: HorizonConfig, reference, n: int = 300) -> np.ndarray:
    """(n, 12) commands of the banded law on the decoupled plant, exploration off."""
    ff_gain = 1.0 / (0.08 * 1.2 / 0.4)
    law = MultivariableImndiController(N_MOD, band=1, config=cfg,
                                       warmup_policy=lambda y, r, prev: ff_gain * r)
    plant, u, out = DecoupledPlant(), np.zeros(P), []
    for k in range(n):
        y = plant.step(u)
        preview = np.array([reference(k + i) for i in range(cfg.horizon + 1)])
        u = law.step(y, reference(k), preview)
        out.append(u.copy())
    return np.array(out)


@pytest.mark.medium
def test_the_moving_penalty_applies_where_the_reference_moves_and_only_there():
    """du_penalty 0.06 with du_penalty_moving 0.3 (moving_mm 0.01): on sines that move by more
    than 0.01 mm over every preview the commands are those of the law with du_penalty 0.3, on a
    reference held still those of the law with 0.06 (both to 1e-9 deg), and the
    penalty matters (the sines' commands differ from the 0.06 law's by more than 0.1 deg)."""
    base = HorizonConfig(exploration_std_deg=0.0, exploration_std_closed_deg=0.0,
                         warmup_samples=120, du_penalty=0.06)
    moving = replace(base, du_penalty_moving=0.3, moving_mm=0.01)

    def held(k):
        return np.full(P, 0.5 if k >= 60 else 0.0)

    sines = _run_law(moving, _reference)
    np.testing.assert_allclose(sines, _run_law(replace(base, du_penalty=0.3), _reference),
                               rtol=0, atol=1e-9)
    assert np.abs(sines - _run_law(base, _reference)).max() > 0.1
    np.testing.assert_allclose(_run_law(moving, held), _run_law(base, held), rtol=0, atol=1e-9)


def test_a_moving_penalty_needs_one_output_per_servo_and_sane_values():
    """du_penalty_moving with p = 2 outputs for m = 3 servos, a negative one or moving_mm 0:
    ControllerError."""
    with pytest.raises(ControllerError, match="one tracked output per servo"):
        HorizonImndiController(2, 3, HorizonConfig(du_penalty_moving=0.1))
    for bad in ({"du_penalty_moving": -0.1}, {"du_penalty_moving": 0.1, "moving_mm": 0.0}):
        with pytest.raises(ControllerError, match="du_penalty_moving"):
            HorizonConfig(**bad)
