"""The closed-loop simulator (irtrack.closedloop.sim.loop): the measurement model, the time line,
packet loss, a pluggable sensor with missing data, the latest-frame-wins host."""

import numpy as np
import pytest

from controller import FeedForward
from irtrack.closedloop.experiments.cases import identification_for, reference_fn
from irtrack.closedloop.experiments.factories import make_ff, make_imndi
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.loop import LoopConfig, ModelSensor, SensorSample, run_loop
from synthetic_data.plant import MorphingPlant, PlantParams


def _ref(t):
    t = np.atleast_1d(t)
    return np.repeat((4.0 * np.sin(6.0 * t))[:, None], 2, axis=1)


def _ident():
    return identification_for(Scenario(sensor="model"), PlantParams())


def _ff():
    ident = _ident()
    return FeedForward(ident.static_gain_mm_per_deg, ident.offset_mm)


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
    ctrl = make_imndi(PlantParams(), _ident(), 0)
    res = run_loop(MorphingPlant(), _BlindSensor(), ctrl, _ref, LoopConfig(duration_s=4.0,
                   extra_stations=(1, 4)))
    assert res.held.sum() > 10
    assert np.all(np.isfinite(res.u_deg))
    held = np.nonzero(res.held)[0]
    np.testing.assert_array_equal(res.u_deg[held, 2:4], res.u_deg[held - 1, 2:4])


def test_newest_frame_host_sends_the_same_frames_as_measuring_every_frame():
    """A latest-frame-wins host (frames="newest") measures ~60 of the 250 frames a
    second, yet with a constant latency it hands the link exactly the frames a host
    measuring every frame would."""

    def run(frames):
        ctrl = make_ff(PlantParams.from_toml(), _ident(), 0)
        return run_loop(MorphingPlant(), ModelSensor(jitter_s=0.0), ctrl,
                        reference_fn(Scenario(controller="ff")),
                        LoopConfig(duration_s=3.0, frames=frames))

    every, newest = run("every"), run("newest")
    np.testing.assert_array_equal(every.sample_frame, newest.sample_frame)
    measured = np.isfinite(newest.frame_processing_s).sum()
    assert measured <= 3.0 * 60 + 2 < np.isfinite(every.frame_processing_s).sum()
    used = newest.fresh
    assert np.all(newest.age_s[used] >= newest.frame_processing_s[
        newest.sample_frame[used].astype(int)] - 1e-12)
