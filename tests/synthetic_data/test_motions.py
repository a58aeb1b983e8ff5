"""Motion scenarios: what irtrack-synth's cameras look at, as pure functions of time."""

import numpy as np
import pytest

from irtrack.records.errors import ConfigError
from synthetic_data.motions import (
    MORPH_AMPLITUDE_MM,
    MORPH_MOTION,
    MORPH_OMEGA_RAD_S,
    MOTION_SCENARIOS,
    make_motion_scenario,
)
from synthetic_data.wing import marker_positions_world


def test_morph_stations_follow_the_sinusoid_and_the_wing_moves():
    """z_i(t) = A sin(omega t + i pi / 6) exactly; positions are the wing's markers in
    that shape and pose, pure functions of time (same t, same positions)."""
    sc = make_motion_scenario("morph", 10, 250.0, seed=0)
    t = 0.137
    z, pose = sc.wing_state(t)
    i = np.arange(1, 13)
    np.testing.assert_array_equal(
        z, MORPH_AMPLITUDE_MM * np.sin(MORPH_OMEGA_RAD_S * t + i * np.pi / 6.0))
    want = MORPH_MOTION.pose_at(t)
    np.testing.assert_array_equal(pose.euler_rad, want.euler_rad)
    np.testing.assert_array_equal(pose.r_BC_mm, want.r_BC_mm)
    p = sc.positions_mm([t, t])
    assert p.shape == (2, 27, 3)
    np.testing.assert_array_equal(p[0], marker_positions_world(sc.layout, z, pose))
    np.testing.assert_array_equal(p[0], p[1])
    static = make_motion_scenario("static", 10, 250.0, seed=0)
    assert not static.wing_state(t)[0].any()
    assert sc.normals_world(t, 0).shape == (27, 3)


def test_wand_then_ground_square_lights_one_object_at_a_time():
    """Wand frames light only the wand's LEDs (isotropic: no axes), the ground frames
    only the square's three (facing down); the wand is seeded."""
    sc = make_motion_scenario("wand", 5, 100.0, seed=3, ground_frames=2)
    n_wand = len(sc.marker_names) - 3
    np.testing.assert_array_equal(sc.active(4), np.arange(n_wand))
    np.testing.assert_array_equal(sc.active(5), np.arange(n_wand, n_wand + 3))
    assert sc.normals_world(0.0, 0) is None
    np.testing.assert_array_equal(sc.normals_world(0.05, 5), np.tile([0.0, 0.0, -1.0], (3, 1)))
    again = make_motion_scenario("wand", 5, 100.0, seed=3, ground_frames=2)
    np.testing.assert_array_equal(sc.positions_mm([0.013]), again.positions_mm([0.013]))


def test_unknown_scenario_and_misplaced_ground_frames_are_refused():
    assert MOTION_SCENARIOS == ("static", "morph", "wand", "bodies")
    with pytest.raises(ConfigError, match="static, morph, wand"):
        make_motion_scenario("flying", 5, 250.0, seed=0)
    with pytest.raises(ConfigError, match="--scenario wand only"):
        make_motion_scenario("morph", 5, 250.0, seed=0, ground_frames=2)
