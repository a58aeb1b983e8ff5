"""The physical scene of the vision loop: LEDs glued off the nominal layout (the renderer draws
them, the tracker knows the nominal layout), and the z baseline captured from a recording of
the unmorphed wing before the run."""

import numpy as np
import pytest

from irtrack.closedloop.sim.vision_sensor import VisionSensor
from irtrack.records.errors import ConfigError
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, glued_layout


def test_glued_leds_are_seeded_and_about_0_3_mm_off():
    """Over 20 seeds x 27 LEDs the 3-D RMS distance from the nominal place is measured
    0.303 mm (set 0.3 mm); a seed gives its layout again; 0 mm is the nominal layout."""
    nominal = default_layout()
    off = np.stack([glued_layout(nominal, s).body_mm - nominal.body_mm for s in range(20)])
    assert np.sqrt(np.mean(np.sum(off**2, axis=-1))) == pytest.approx(0.3, rel=0.1)
    assert np.array_equal(glued_layout(nominal, 5).body_mm, glued_layout(nominal, 5).body_mm)
    assert not np.array_equal(glued_layout(nominal, 5).body_mm, glued_layout(nominal, 6).body_mm)
    assert np.array_equal(glued_layout(nominal, 5, 0.0).body_mm, nominal.body_mm)
    assert glued_layout(nominal, 5).names == nominal.names
    with pytest.raises(ConfigError, match="placement_error_mm"):
        glued_layout(nominal, 5, -0.1)


def _z_error_mm(sensor: VisionSensor, z_mm: np.ndarray, n: int = 12) -> float:
    err = [sensor.observe(f, f / 250.0, z_mm).z_mm - z_mm for f in range(n)]
    return float(np.sqrt(np.mean(np.square(err))))


@pytest.mark.slow
def test_baseline_captured_from_the_unmorphed_wing_absorbs_the_glue():
    """The wing as glued (seed 2), the true rig, the trailing edge morphed 0..2 mm: with the
    baseline captured from 0.2 s of the unmorphed wing the z error is measured 0.013 mm RMS
    (goal <= 0.05); taken from the nominal layout instead it is 0.145 mm, the glue's z
    error (> 0.1)."""
    rig, nominal = default_rig(), default_layout()
    glued = glued_layout(nominal, 2)
    z = np.linspace(0.0, 2.0, nominal.n_stations)
    captured = VisionSensor(rig, layout=nominal, scene_layout=glued)
    assert not np.allclose(captured.baseline.body_mm, nominal.body_mm, atol=0.05)
    assert _z_error_mm(captured, z) <= 0.05
    copied = VisionSensor(rig, layout=nominal, scene_layout=glued, baseline_s=0.0)
    assert np.array_equal(copied.baseline.body_mm, nominal.body_mm)
    assert _z_error_mm(copied, z) > 0.1
