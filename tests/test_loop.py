"""The closed-loop simulator (irtrack.loop), the experiments and the irtrack-run CLI."""

import json

import numpy as np
import pytest

from controller import FeedForward
from irtrack.cli.run import main
from irtrack.errors import ConfigError
from irtrack.experiments import (
    Scenario,
    identified_static_map,
    run_case,
    run_identification,
)
from irtrack.loop import LoopConfig, ModelSensor, SensorSample, run_loop
from synthetic_data.plant import MorphingPlant, PlantParams


def _ref(t):
    t = np.atleast_1d(t)
    return np.repeat((4.0 * np.sin(6.0 * t))[:, None], 2, axis=1)


def _ff():
    k, c = identified_static_map(PlantParams())
    return FeedForward(k, c)


def test_model_sensor_noise_latency_and_determinism():
    """0.05 mm noise (measured std 0.0501 over 4000 x 12 draws), 6 +- 0.5 ms latency."""
    s1, s2 = ModelSensor(seed=3), ModelSensor(seed=3)
    z = np.arange(12.0)
    samples = [s1.observe(f, f / 250, z) for f in range(4000)]
    err = np.array([s.z_mm - z for s in samples])
    assert err.std() == pytest.approx(0.05, rel=0.03)
    lat = np.array([s.processing_s for s in samples])
    assert lat.min() >= 0.0055 and lat.max() <= 0.0065
    again = s2.observe(0, 0.0, z)
    np.testing.assert_array_equal(again.z_mm, samples[0].z_mm)


def test_loop_timing_is_explicit_and_consistent():
    """250 FPS, 6 ms processing, 60 Hz link: every tick gets a fresh frame; the age at control
    time is processing + up to one frame interval (measured 6.0 .. 10.0 ms, mean 8.0 ms)."""
    res = run_loop(MorphingPlant(), ModelSensor(jitter_s=0.0, seed=1), _ff(), _ref,
                   LoopConfig(duration_s=2.0))
    ages = res.age_s[res.fresh]
    assert res.fresh[1:].all()
    assert ages.min() >= 0.006 - 1e-9 and ages.max() <= 0.010 + 1e-9
    assert ages.mean() == pytest.approx(0.008, abs=0.0005)
    np.testing.assert_allclose(res.frame_t_mid_s[1] - res.frame_t_mid_s[0], 1 / 250)
    assert res.z_true_mm.shape == (len(res.t_s), 12)
    assert res.fine_z_mm.shape[1] == 12
    assert res.timing["link_rate_hz"] == 60.0


def test_loop_is_deterministic_from_its_seed():
    a, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, duration_s=7.0, seed=5))
    b, _ = run_case(Scenario(controller="imndi", omega_rad_s=12.0, duration_s=7.0, seed=5))
    assert a == b


def test_packet_loss_holds_the_command():
    """20 % packet loss: about 20 % of the ticks carry no fresh sample (measured 19 %)."""
    res = run_loop(MorphingPlant(), ModelSensor(seed=2), _ff(), _ref,
                   LoopConfig(duration_s=5.0, packet_loss=0.2, seed=4))
    lost = 1.0 - res.fresh[1:].mean()
    assert 0.14 < lost < 0.26
    u = res.u_deg[:, 2]
    stale = ~res.fresh
    stale[0] = False
    np.testing.assert_array_equal(u[stale], u[np.nonzero(stale)[0] - 1])


class _BlindSensor:
    """A pluggable sensor that loses the controlled stations on every 5th frame."""

    frame_rate_hz = 250.0

    def observe(self, frame, t_mid_s, z_true_mm):
        z = np.array(z_true_mm, dtype=float)
        if frame % 5 == 0:
            z[2:4] = np.nan
        return SensorSample(z, 0.004)


def test_pluggable_sensor_with_missing_data_makes_the_controller_hold():
    from irtrack.experiments import make_imndi

    ctrl = make_imndi(PlantParams(), 0)
    res = run_loop(MorphingPlant(), _BlindSensor(), ctrl, _ref, LoopConfig(duration_s=4.0,
                   extra_stations=(1, 4)))
    assert res.held.sum() > 10
    assert np.all(np.isfinite(res.u_deg))
    held = np.nonzero(res.held)[0]
    np.testing.assert_array_equal(res.u_deg[held, 2:4], res.u_deg[held - 1, 2:4])


def test_recommended_imndi_beats_ff_and_the_literal_law():
    """omega = 6 rad/s, undisturbed, seed 0: RMS FF 1.43 mm, IM-NDI (recommended) 0.16 mm,
    literal eq. (23) 4.1 mm (measured). IM-NDI must cut the error by > 64.4 % (the paper's)."""
    ff, _ = run_case(Scenario(controller="ff", omega_rad_s=6.0))
    im, res = run_case(Scenario(controller="imndi", omega_rad_s=6.0))
    lit, _ = run_case(Scenario(controller="imndi-paper", omega_rad_s=6.0))
    assert im.rms_mm < (1 - 0.644) * ff.rms_mm
    assert im.W_b_mm < 1.355
    assert lit.rms_mm > im.rms_mm
    eps = res.rls_error_mm[res.fresh & (res.t_s > 6)]
    assert np.sqrt(np.nanmean(eps**2)) < 0.2  # the online model predicts one step well


def test_recommended_imndi_reaches_the_paper_L_b_at_omega_12():
    """omega = 12 rad/s, undisturbed, the table's seed (30): L_b 10.98 mm, W_b 0.38 mm
    (measured; paper 10.82 / 2.08). The previous switching (planned reversal > 0.3 deg, ZV-split
    jump) turns the output back before the tip: L_b 10.07 mm (measured), below the paper."""
    sc = Scenario(controller="imndi", omega_rad_s=12.0, seed=30)
    im, _ = run_case(sc)
    assert im.L_b_mm >= 10.8187
    assert im.W_b_mm <= 2.075
    old, _ = run_case(sc, controller_overrides={
        "backlash_threshold_deg": 0.3, "backlash_shaper": ((0.62, 0), (0.38, 2))})
    assert old.L_b_mm < 10.8187


def test_identification_error_is_bounded_and_starts_at_1_5_s():
    """Open-loop 20 deg sweep 0.2 pi .. 4 pi rad/s, RLS on at 1.5 s: no update before 1.5 s,
    RMS one-step error 0.14-0.23 mm afterwards (measured; dy per sample up to ~1 mm)."""
    res = run_identification(duration_s=20.0)
    assert np.all(np.isnan(res.eps_mm[res.t_s < 1.5]))
    for t0, t1 in ((1.5, 3.0), (3.0, 5.0), (5.0, 10.0), (15.0, 20.0)):
        assert res.rms_error_mm(t0, t1) < 0.4


def test_scenario_toml_typo_names_the_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('controller = "ff"\nomgea_rad_s = 3.0\n')
    with pytest.raises(ConfigError, match="omgea_rad_s"):
        Scenario.from_toml(path)
    with pytest.raises(ConfigError, match="unknown controller 'fff'"):
        Scenario(controller="fff")


def test_cli_unknown_controller_one_line_exit_2(capsys):
    assert main(["--controller", "mpc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown controller 'mpc'" in err[0]


def test_cli_plant_typo_exit_2(tmp_path, capsys):
    bad = tmp_path / "p.toml"
    bad.write_text("[backlash]\nwidth = 6\n")
    assert main(["--plant", str(bad), "--controller", "ff"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'width'" in err[0]


def test_cli_single_run_json(tmp_path, capsys):
    out = tmp_path / "one.json"
    assert main(["--controller", "ff", "--omega", "12", "--duration-s", "8", "--sensor", "model",
                 "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    for key in ("rms_mm", "W_b_mm", "L_b_mm"):
        assert np.isfinite(doc[key])
    assert "W_b" in capsys.readouterr().out
