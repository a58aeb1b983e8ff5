"""Levels and settings (irtrack.detect.levels): background statistics, config checks."""

import numpy as np
import pytest

from irtrack.detect.levels import DetectorConfig, estimate_levels
from irtrack.records.errors import ConfigError

from ._blobs import grid_blobs, render


def test_levels_from_background_statistics():
    """Background 8 DN and noise ~2 DN are recovered from a frame with blobs; the
    automatic threshold is background + max(6 sigma, 12 DN)."""
    rng = np.random.default_rng(10)
    img = render((512, 512), grid_blobs(rng, 5, 80), 1.5, 200.0, rng)
    lv = estimate_levels(img)
    assert abs(lv.background_dn - 8) <= 0.5 and 1.7 < lv.noise_dn < 2.4
    assert lv.threshold_dn == pytest.approx(lv.background_dn + max(6 * lv.noise_dn, 12.0))
    assert lv.saturation_dn == 255


def test_config_validation():
    with pytest.raises(ConfigError, match="window_radius_px"):
        DetectorConfig(window_radius_px=1)
    with pytest.raises(ConfigError, match="merge_roundness"):
        DetectorConfig(merge_roundness=1.5)
    with pytest.raises(ConfigError, match="unknown key.*'treshold_dn'"):
        DetectorConfig.from_dict({"treshold_dn": 30})
    assert DetectorConfig.from_dict({"threshold_dn": 30}).threshold_dn == 30
