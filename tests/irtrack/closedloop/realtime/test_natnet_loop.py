"""The loop over NatNet: NatNetSensor reading a NatNetServer through the PyPI natnet client
(z from the markers and from the rigid body, timing, errors), run_realtime on a scripted
clock, and irtrack-run --sensor natnet end to end on the in-process plant."""

import json
import threading
import time

import numpy as np
import pytest

from irtrack.cli.run import main as run_main
from irtrack.closedloop.experiments.factories import SENSORS
from irtrack.closedloop.realtime.loop import RealtimeConfig, capture_baseline, run_realtime
from irtrack.closedloop.realtime.natnet_sensor import NatNetSensor, NatNetSensorError, parse_server
from irtrack.links.natnet.model import Stamps, StreamFrame, StreamModel
from irtrack.links.natnet.server import NatNetServer, clock_ticks
from irtrack.records.errors import ConfigError
from irtrack.records.marker_flags import MARKER_LOST
from synthetic_data.wing import BASELINE_POSE, default_layout, marker_positions_world

LAYOUT = default_layout()
Z_MM = np.linspace(-3.0, 3.0, 12)


def wing_frame(k: int, t0: int, drop: tuple = ()) -> StreamFrame:
    """The wing at BASELINE_POSE with z = Z_MM, frame k of a 250 Hz stream from tick t0."""
    points = marker_positions_world(LAYOUT, Z_MM, BASELINE_POSE)
    flags = np.zeros(len(LAYOUT), np.uint8)
    for i in drop:
        points[i] = np.nan
        flags[i] = MARKER_LOST
    mid = t0 + k * 4_000_000
    return StreamFrame(k, points, flags, np.zeros(len(LAYOUT)), np.zeros((0, 3)),
                       BASELINE_POSE.R_world_from_body, BASELINE_POSE.r_BC_mm, 0.0,
                       Stamps(k / 250, mid, mid + 1_000_000))


class Streamer:
    """A NatNetServer on free ports streaming wing frames at 250 Hz from a thread."""

    def __init__(self, model=None, drop=()):
        self.server = NatNetServer(model or StreamModel.from_layout(LAYOUT), "127.0.0.1", 0, 0)
        self.stop = threading.Event()
        self.drop = drop
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        t0, k = clock_ticks(), 0
        while not self.stop.is_set():
            due = t0 + k * 4_000_000 + 2_000_000  # frames leave 2 ms after mid-exposure
            now = clock_ticks()
            if now < due:
                time.sleep((due - now) / 1e9)
            self.server.send(wing_frame(k, t0, self.drop))
            k += 1

    def sensor(self, **kw) -> NatNetSensor:
        return NatNetSensor(f"127.0.0.1:{self.server.command_port}", LAYOUT,
                            data_port=self.server.data_port, **kw)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)
        self.server.close()


@pytest.mark.slow
@pytest.mark.parametrize("body_frame", ["markers", "rigid-body"])
def test_sensor_measures_z_and_the_age_of_a_stream(body_frame):
    """z equals the wing's to 1e-4 mm (float32 metres) with F_B from the markers or from the
    rigid body; the clock is 1e9 ticks/s; latency = transmit - mid ~2 ms (the server stamps
    the transmit); the exposure midpoints lie 2-50 ms before now and 4 ms apart (the
    source's spacing, not the arrival's)."""
    with Streamer() as st, st.sensor(body_frame=body_frame) as sensor:
        sensor.start(timeout_s=5.0)
        wait_until = time.monotonic() + 5.0  # the first frames may wait for compiled code
        while len(sensor.samples) < 11 and time.monotonic() < wait_until:
            time.sleep(0.01)
        time.sleep(0.3)  # and the frames queued behind them are measured
        sample = sensor.latest()
        t_now = time.monotonic()
        samples = list(sensor.samples[-10:])
    assert sensor.marker_set == LAYOUT.name
    assert np.abs(sample.z_mm - Z_MM).max() < 1e-4
    assert abs(sensor.clock_hz - 1e9) < 1e3
    assert 0.002 <= sample.latency_s < 0.02
    assert 0.002 <= t_now - sample.t_mid_s < 0.05
    spacing = np.diff([s.t_mid_s for s in samples])
    # the source's spacing; the clock offset only ever shrinks, by the arrival jitter
    assert abs(np.median(spacing) - 0.004) < 1e-6 and np.abs(spacing - 0.004).max() < 1e-3
    assert sensor.stats.errors == 0 and sensor.stats.frame_number_gaps == 0


@pytest.mark.slow
def test_sensor_reports_missing_markers_as_nan_and_a_scene_mismatch_by_name():
    te3 = LAYOUT.trailing_edge_indices[2]
    with Streamer(drop=(te3,)) as st, st.sensor() as sensor:
        sensor.start(timeout_s=5.0)
        z = sensor.latest().z_mm
    assert np.isnan(z[2]) and np.abs(np.delete(z, 2) - np.delete(Z_MM, 2)).max() < 1e-4
    other = StreamModel("other", tuple(f"m{i}" for i in range(len(LAYOUT))))
    with Streamer(model=other) as st, st.sensor() as sensor:
        with pytest.raises(NatNetSensorError, match="no marker set named 'SmartX-Alpha-like"):
            sensor.start(timeout_s=1.0)


@pytest.mark.medium
def test_no_server_is_named_with_the_fix():
    with pytest.raises(NatNetSensorError, match="no NatNet server answered at 127.0.0.1:9"):
        NatNetSensor("127.0.0.1:9").start(timeout_s=0.3)
    with pytest.raises(ConfigError, match="HOST:PORT"):
        parse_server("127.0.0.1:x")
    with pytest.raises(ConfigError, match="real time"):
        SENSORS["natnet"](None, None).observe(0, 0.0, np.zeros(12))


class ScriptedSensor:
    """A new sample every second tick (30 Hz), z = 1 mm, exposed 5 ms before the tick."""

    def __init__(self, clock):
        self.clock, self.samples, self.frame_rate_hz = clock, [], 30.0

    def latest(self):
        from irtrack.closedloop.realtime.natnet_sensor import NatNetSample

        k = int(round(self.clock.t * 60))
        if k % 2 == 0 and (not self.samples or self.samples[-1].frame_number != k):
            self.samples.append(NatNetSample(len(self.samples) + 1, k, self.clock.t - 0.005,
                                             0.003, np.ones(12)))
        return self.samples[-1] if self.samples else None


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


class Recorder:
    preview_steps, held = 2, False

    def __init__(self):
        self.calls = []

    def step(self, y, y_ref, preview=None):
        self.calls.append((y.copy(), y_ref.copy(), preview))
        return np.array([3.0, -3.0])


class Link:
    def __init__(self):
        self.sent = []

    def send(self, u):
        self.sent.append(np.array(u))
        return True


def test_run_realtime_steps_on_fresh_samples_and_ends_neutral():
    """1 s at 60 Hz on a scripted clock: 61 ticks, fresh every other one (share 31/61), the
    controller's preview starts at the sample's exposure, age 5 ms, commands every tick with
    the controlled pair in stations 3-4, then neutral once."""
    clock = Clock()
    ctrl, link = Recorder(), Link()
    ref = lambda t: np.repeat(np.atleast_1d(t)[:, None], 2, axis=1)  # noqa: E731
    res = run_realtime(ScriptedSensor(clock), link, ctrl, ref, RealtimeConfig(1.0),
                       clock=clock, sleep=clock.sleep)
    assert len(res.t_s) == 61 and res.fresh.sum() == 31 == len(ctrl.calls)
    assert np.allclose(res.age_s[res.fresh], 0.005)
    y, y_ref, preview = ctrl.calls[1]
    assert np.allclose(preview[:, 0], res.sample_t_mid_s[2] + np.arange(3) / 60)
    assert len(link.sent) == 62 and not link.sent[-1].any()
    assert link.sent[0][2] == 3.0 and link.sent[0][3] == -3.0
    assert np.isnan(res.z_true_mm).all() and res.timing["late_ticks"] == 0
    assert np.all(np.diff(res.frame_t_mid_s) > 0)


@pytest.mark.slow
def test_irtrack_run_over_natnet_on_the_in_process_plant(tmp_path, capsys):
    """--servo-link sim: the plant, cameras and NatNet server on a thread, the loop over
    127.0.0.1, 9 s of real time at omega 3 (the least delay-sensitive case): sensor
    natnet, every line applied. Real time on a shared machine: fresh samples measured 100 %
    at load 2 and 79-86 % at load 12-14 (one process, one GIL), RMS ~0.3 mm (at omega 12 a
    load of 14 took it to 2.6 mm); the gates (> 50 %, < 1.5 mm) fail a loop that does not
    close (no samples; 2.8 mm RMS for an output that stays at 0), not a busy host."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "r.json"
    rc = run_main(["--sensor", "natnet", "--natnet-server", f"127.0.0.1:{port}",
                   "--natnet-data-port", "0", "--servo-link", "sim", "--omega", "3",
                   "--duration-s", "9", "--disturbance", "off", "--json", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["sensor"] == "natnet" and doc["real_time"] is True
    assert doc["fresh_sample_share"] > 0.5 and doc["rms_mm"] < 1.5
    assert doc["link"]["send_errors"] == 0 and doc["link"]["far_end"]["lost"] == 0
    assert "real time" in capsys.readouterr().out


@pytest.mark.slow
def test_baseline_captured_with_the_servos_at_neutral_becomes_the_reference_of_z():
    """The stream holds z = Z_MM against the scene's nominal shape; 0.3 s at neutral (sent at
    60 Hz, averaged over the second half) makes that shape the baseline: z -> 0 (1e-4 mm)."""
    link = Link()
    with Streamer() as st, st.sensor() as sensor:
        sensor.start(timeout_s=5.0)
        assert np.abs(sensor.latest().z_mm - Z_MM).max() < 1e-4
        n = capture_baseline(sensor, link, 0.3)
        time.sleep(0.02)
        z = sensor.latest().z_mm
    assert n >= 20 and len(link.sent) == 19 and not np.any(link.sent)
    assert np.abs(z).max() < 1e-4


@pytest.mark.parametrize("argv, message", [
    (["--sensor", "natnet"], "--servo-link udp://HOST:PORT, serial://DEVICE?baud=B or sim"),
    (["--sensor", "natnet", "--servo-link", "sim", "--seeds", "3"], "--seeds does not apply"),
    (["--sensor", "natnet", "--servo-link", "tcp://x:1"], "expected sim, udp://HOST:PORT"),
    (["--sensor", "natnet", "--servo-link", "sim", "--natnet-server", "h:x"], "HOST:PORT"),
    (["--sensor", "model", "--servo-link", "sim"], "--servo-link applies to --sensor natnet"),
])
def test_irtrack_run_natnet_bad_input_is_one_line(argv, message, capsys):
    assert run_main(argv) == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]
