"""Simulated time in the vision loop never reads the host's clock: the processing delay comes
from a seeded latency model, the kernels are compiled before the run, and a slow host gives
the same run."""

import logging
import time

import numba
import numpy as np
import pytest

import irtrack.detect.tiles.tile_centroid
import irtrack.detect.tiles.tile_kernel
import irtrack.detect.tiles.tile_pixels
import synthetic_data.plant
import synthetic_data.tiles
from irtrack.closedloop.experiments.runner import run_vision_case, warm_up_plant
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.vision_sensor import LatencyModel, VisionSensor, note_if_slow
from irtrack.pipeline.tracker import Tracker
from irtrack.records.errors import ConfigError
from synthetic_data.plant import MorphingPlant, PlantParams
from synthetic_data.smartx_rig import default_rig

KERNEL_MODULES = (irtrack.detect.tiles.tile_centroid, irtrack.detect.tiles.tile_kernel,
                  irtrack.detect.tiles.tile_pixels, synthetic_data.plant, synthetic_data.tiles)


def test_latency_models_parse_and_refuse():
    assert LatencyModel.parse("paper") == LatencyModel("paper", 0.005, 0.007)
    assert LatencyModel.parse("fixed:6.5") == LatencyModel("fixed", 0.0065, 0.0065)
    assert LatencyModel.parse("measured").kind == "measured"
    for bad in ("fixed", "fixed:-1", "fixed:x", "paper:3", "host", ""):
        with pytest.raises(ConfigError, match="latency model"):
            LatencyModel.parse(bad)
    with pytest.raises(ConfigError, match="latency_model must be"):
        Scenario(sensor="vision", latency_model=True)


def test_latency_draws_depend_on_the_seed_only():
    """The paper model draws from [5, 7] ms whatever the host took; fixed gives its value;
    measured gives the host's time; every kind takes one draw, so the stream is the same."""
    paper, fixed, measured = (LatencyModel.parse(t) for t in ("paper", "fixed:6", "measured"))
    a = [paper.processing_s(np.random.default_rng(3), host) for host in (0.001, 0.5)]
    assert a[0] == a[1] and 0.005 <= a[0] <= 0.007
    assert fixed.processing_s(np.random.default_rng(3), 0.5) == 0.006
    assert measured.processing_s(np.random.default_rng(3), 0.5) == 0.5
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    paper.processing_s(rng_a, 0.0)
    measured.processing_s(rng_b, 0.0)
    assert rng_a.random() == rng_b.random()


@pytest.mark.medium
def test_a_slow_block_gets_one_note_a_quick_one_none(caplog):
    with caplog.at_level(logging.WARNING):
        with note_if_slow("compiling kernels (first run only) ...", after_s=0.02):
            time.sleep(0.1)
        with note_if_slow("quick", after_s=0.1):
            pass
        time.sleep(0.15)
    assert [r.getMessage() for r in caplog.records] == ["compiling kernels (first run only) ..."]


def _signatures() -> int:
    return sum(len(obj.signatures) for module in KERNEL_MODULES for obj in vars(module).values()
               if isinstance(obj, numba.core.registry.CPUDispatcher))


@pytest.mark.slow
def test_no_kernel_compiles_once_the_sensor_is_built():
    """Building the sensor (its warm-up of two frame sets) and warming the plant compile every
    kernel the loop uses: a few frame sets and plant steps afterwards add no signature."""
    sensor = VisionSensor(default_rig(), baseline_s=0.0)
    warm_up_plant(PlantParams())
    before = _signatures()
    plant = MorphingPlant(PlantParams())
    for frame in range(3):
        plant.advance(np.full(12, 5.0), 6)
        sensor.observe(frame, frame / 250.0, plant.z_mm)
    assert _signatures() == before > 0


@pytest.mark.slow
def test_a_slow_host_gives_the_same_run(monkeypatch):
    """The tracker made >= 4 ms slower for every frame set of the run (as a loaded machine or
    a cold JIT would): the host's measured latency shows it, yet every measurement, delay
    and figure of the run is identical, bit for bit (the default latency model)."""
    scenario = Scenario(omega_rad_s=12.0, duration_s=7.0, sensor="vision", calibration="true")
    fig_a, vis_a, res_a, _ = run_vision_case(scenario)
    process, calls = Tracker.process, []

    def slow_process(self, frame_set, time_s=None):
        calls.append(time_s)
        time.sleep(0.004)
        return process(self, frame_set, time_s)

    monkeypatch.setattr(Tracker, "process", slow_process)
    fig_b, vis_b, res_b, _ = run_vision_case(scenario)
    assert len(calls) > np.isfinite(res_b.frame_processing_s).sum() > 300
    assert vis_b.latency_ms_p50 >= 4.0
    assert (fig_b.rms_mm, fig_b.W_b_mm, fig_b.L_b_mm) == (fig_a.rms_mm, fig_a.W_b_mm,
                                                          fig_a.L_b_mm)
    assert vis_b.delay_ms == vis_a.delay_ms
    for name in ("frame_z_measured_mm", "frame_processing_s", "u_deg", "age_s"):
        assert np.array_equal(getattr(res_a, name), getattr(res_b, name), equal_nan=True), name
