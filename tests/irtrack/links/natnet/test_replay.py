"""A recorded dataset served over NatNet: the replay's schedule, and positions equal to
irtrack-track's markers CSV, in memory and through the PyPI natnet client."""

import csv

import numpy as np
import pytest

from irtrack.cli.track import main as track_main
from irtrack.io.framesource import FrameSource
from irtrack.links.natnet.replay import DatasetReplay
from irtrack.links.natnet.server import CLOCK_HZ
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig
from synthetic_data.cli import main as synth_main

N_FRAMES = 4


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("natnet")
    out = root / "d"
    assert synth_main(["--out", str(out), "--frames", str(N_FRAMES), "--seed", "4",
                       "--resolution", "1024x1024", "--quiet"]) in (0, None)
    assert track_main(["--frames", str(out), "--calibration", str(out / "calibration.toml"),
                       "--scene", str(out / "scene.toml"), "--out", str(root / "m.csv"),
                       "--quiet"]) == 0
    ref = {}
    with open(root / "m.csv", newline="") as f:
        for r in csv.DictReader(f):
            xyz = [float(r[k]) if r[k] else np.nan for k in ("x_mm", "y_mm", "z_mm")]
            ref.setdefault(int(r["frame"]), []).append(xyz)
    return out, {k: np.array(v) for k, v in ref.items()}


class FakeClock:
    """Ticks that move only when slept, or by `step` per reading (a slow host)."""

    def __init__(self, step: int = 0):
        self.t, self.step = 10**12, step

    def __call__(self) -> int:
        self.t += self.step
        return self.t

    def sleep(self, s: float) -> None:
        self.t += round(s * CLOCK_HZ)


def replay(dataset, clock, repeat=True):
    out, _ = dataset
    return DatasetReplay(FrameSource(out), Rig.load(out / "calibration.toml"),
                         MarkerLayout.load(out / "scene.toml"), 250.0, repeat=repeat,
                         clock=clock, sleep=clock.sleep)


@pytest.mark.slow
def test_replay_keeps_the_schedule_and_equals_irtrack_track(dataset):
    """Two passes: frame numbers repeat, slots 4 ms apart, timestamps increase; the positions
    equal the CSV (6 decimals) in every pass."""
    clock = FakeClock()
    r = replay(dataset, clock)
    frames = [f for _, f in zip(range(2 * N_FRAMES), r, strict=False)]
    assert [f.frame_number for f in frames] == list(range(N_FRAMES)) * 2
    mids = np.array([f.stamps.mid_exposure for f in frames])
    assert set(np.diff(mids)) == {CLOCK_HZ // 250}
    assert np.all(np.diff([f.stamps.timestamp_s for f in frames]) > 0)
    for f in frames:
        assert np.nanmax(np.abs(f.markers_world_mm - dataset[1][f.frame_number])) < 1e-6
        assert f.R_world_from_body is not None
    assert r.stats.late_frames == 0 and r.stats.passes == 1


@pytest.mark.slow
def test_a_slow_first_pass_slips_the_schedule(dataset):
    """Each clock reading costs 5 ms (slower than 250 Hz): frames are late, counted, and the
    slots never lie in the future of their transmit."""
    clock = FakeClock(step=5 * CLOCK_HZ // 1000)
    r = replay(dataset, clock, repeat=False)
    frames = list(r)
    assert len(frames) == N_FRAMES and r.stats.late_frames == N_FRAMES - 1
    assert all(f.stamps.data_received >= f.stamps.mid_exposure for f in frames)


@pytest.mark.slow
def test_irtrack_serve_streams_the_dataset_to_a_natnet_client(dataset, natnet_serve):
    """The command line on free ports: >= 8 frames decoded (two passes), every one with the
    wing box as a valid rigid body and the marker set equal to the CSV within 0.01 mm
    (measured: 3e-5 mm, float32 metres)."""
    out, ref = dataset
    frames, _, rc, tail = natnet_serve(
        ["--frames", str(out), "--calibration", str(out / "calibration.toml"), "--scene",
         str(out / "scene.toml"), "--repeat", "--duration-s", "20"], 2 * N_FRAMES, 10)
    assert rc == 0, tail
    assert "streamed" in tail and "Traceback" not in tail
    assert len(frames) >= 2 * N_FRAMES
    worst = 0.0
    for f in frames:
        (ms,) = f.marker_sets
        pts = np.array(ms.marker_pos_list) * 1000.0
        worst = max(worst, float(np.nanmax(np.abs(pts - ref[f.prefix.frame_number]))))
        assert f.rigid_bodies[0].tracking_valid
    assert worst < 0.01
