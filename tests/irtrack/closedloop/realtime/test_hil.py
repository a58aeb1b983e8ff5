"""The hardware-in-the-loop plant (irtrack-serve --plant) driven off the wall clock: servo
lines applied at their arrival, lost and reordered lines counted and ignored, the watchdog,
and a measured frame that carries the servo link's counters."""

import numpy as np
import pytest

from irtrack.closedloop.realtime.hil import SERVO_CHANNELS, SERVO_DEVICE_ID, HilPlant
from irtrack.links.servo_link import encode_command

pytestmark = pytest.mark.slow  # the plant's and the renderer's kernels compile first


@pytest.fixture(scope="module")
def hil_class_warm():
    """One warm-up (numba kernels) for the module; each test builds its own plant."""
    HilPlant().warm_up()


def plant(watchdog_s=0.25) -> HilPlant:
    hil = HilPlant(watchdog_s=watchdog_s)
    hil.t0 = 0.0  # plant time = the arrival times given below
    return hil


def command(seq, deg):
    u = np.zeros(12)
    u[2:4] = deg
    return encode_command(seq, 0, u)


def test_commands_apply_at_their_arrival_and_the_watchdog_returns_to_neutral(hil_class_warm):
    """20 deg from 0.1 s: the servos of module 2 move there (and no other); commands stop at
    0.3 s: held until 0.55 s, then neutral, so by 1.5 s the servos are back near 0."""
    hil = plant()
    for k, t in enumerate(np.arange(0.1, 0.3, 1 / 60)):
        hil.deliver(command(k, 20.0), arrival_s=t)
    hil._advance(0.099)
    assert np.abs(hil.plant.angle_deg).max() == 0.0  # nothing before the first arrival
    hil._advance(0.5)
    assert np.allclose(hil.plant.angle_deg[2:4], 20.0, atol=1.0)
    assert np.abs(np.delete(hil.plant.angle_deg, [2, 3])).max() == 0.0
    assert not hil.receiver.tripped  # 0.5 s: still holding the last command
    hil._advance(1.5)
    assert hil.receiver.tripped and hil.receiver.stats.watchdog_trips == 1
    assert np.abs(hil.plant.angle_deg[2:4]).max() < 1.0


def test_lost_and_reordered_lines_are_counted_and_ignored(hil_class_warm):
    hil = plant()
    for seq, t in ((0, 0.01), (2, 0.02), (1, 0.03), (3, 0.04)):
        hil.deliver(command(seq, 5.0 * seq), arrival_s=t)
    hil.deliver(b"$IRSV,garbage\n", arrival_s=0.05)
    hil._advance(0.06)
    s = hil.receiver.stats
    assert (s.accepted, s.lost, s.stale, s.corrupt) == (3, 1, 1, 1)
    assert hil.receiver.last.seq == 3 and hil.receiver.command_deg(0.06)[2] == 15.0


def test_a_measured_frame_carries_the_wing_and_the_link_counters(hil_class_warm):
    """Frame 10 at rest: every marker tracked, F_B known, z within 0.1 mm of the plant's
    (measured ~0.014 mm RMS), and the device channels as named in the model."""
    hil = plant()
    hil.deliver(command(7, 0.0), arrival_s=0.001)
    hil.warm_up()
    frame = hil.measure(10)
    assert frame.frame_number == 10 and frame.R_world_from_body is not None
    assert np.isfinite(frame.markers_world_mm).all()
    assert np.sqrt(np.mean(np.square(hil.stats.z_error_mm[-1]))) < 0.1
    values = dict(zip(SERVO_CHANNELS, frame.device_values[SERVO_DEVICE_ID], strict=True))
    assert values["accepted"] == 1 and values["last_seq"] == 7 and values["neutral"] == 0
    assert frame.stamps.mid_exposure == round((10 / 250 + hil.exposure_s / 2) * 1e9)
