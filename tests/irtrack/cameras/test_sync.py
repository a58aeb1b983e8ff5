"""Frame sets from fake cameras with jitter, a lost frame every 50, a 10 % slow camera.

The fakes run on modelled time (no wall clock): each camera's grabs are merged in the order
they reach the host, which is not the order of their exposures, and fed to the Grouper."""

import numpy as np
import pytest

from irtrack.cameras.backend import CameraSettings
from irtrack.cameras.fake import FakeCamera
from irtrack.cameras.sync import Grouper
from irtrack.pipeline.tracker import Tracker
from irtrack.records.markers import MarkerLayout
from irtrack.records.rig import Rig

RATE_HZ = 250.0
N_GRABS = 160
CAMS = [f"cam{i}" for i in range(5)]


def fakes(dataset, ptp: bool, trigger: str = "line1"):
    """Five fakes: timestamp jitter 20 us, host jitter 300 us; cam3 loses every 50th frame;
    cam4's host path is 10 % slower than the frame rate (its 4-frame queue drops the oldest);
    cam1's clock is 12.5 s off and 40 ppm fast (ignored with PTP)."""
    cams = {}
    for i, name in enumerate(CAMS):
        extra = {"jitter_us": 20.0, "host_jitter_us": 300.0, "seed": 10 + i,
                 "clock_offset_s": 12.5 if i == 1 else 0.0, "drift_ppm": 40.0 if i == 1 else 0}
        if name == "cam3":
            extra["drop_every"] = 50
        if name == "cam4":
            extra.update(slow=0.1, queue=4)
        cam = FakeCamera(name, str(dataset / name))
        cam.open()
        cam.configure(CameraSettings(frame_rate_hz=RATE_HZ, trigger=trigger, ptp=ptp,
                                     extra=extra))
        cam.start()
        cams[name] = cam
    return cams


def arrivals(cams):
    """Every camera's first N_GRABS grabs, in the order they reach the host."""
    grabs = [(g.host_time_s, name, g) for name, cam in cams.items()
             for g in (cam.grab() for _ in range(N_GRABS))]
    return [(name, g) for _, name, g in sorted(grabs, key=lambda x: x[0])]


def group(cams, mode, ptp, arrived=None):
    grouper = Grouper(CAMS, 1 / RATE_HZ, mode, tolerance=0.25, max_wait_s=0.05, ptp=ptp)
    sets = []
    for name, g in arrived or arrivals(cams):
        sets += grouper.add(name, g)
    return grouper, sets + grouper.flush()


@pytest.mark.parametrize("mode, ptp", [("counter", False), ("timestamp", True)])
@pytest.mark.medium
def test_sets_never_mix_exposures_and_every_drop_is_counted(camera_dataset, mode, ptp):
    """By trigger count, and by PTP timestamps (tolerance 0.25 period): every frame set holds
    one exposure; each camera's missing views = the exposures it did not deliver (cam3: 1 in
    50 lost on the link, cam4: its queue's drops) exactly; arrival order is not set order."""
    cams = fakes(camera_dataset, ptp)
    arrived = arrivals(cams)
    grouper, sets = group(cams, mode, ptp, arrived)
    last = min(max(g.counter for g in (fs.grabs.get(c) for fs in sets) if g) for c in CAMS)
    keys = [fs.key for fs in sets]
    assert keys == sorted(keys) and len(set(keys)) == len(keys)
    for fs in sets:
        shown = {g.counter for g in fs.grabs.values()}
        assert shown == {fs.key}, (fs.key, shown)  # one exposure per set
        assert {g.exposure for g in fs.grabs.values()} == {cams["cam0"].frame_of(fs.key)}
    inside = [fs for fs in sets if fs.key <= last]
    for c in CAMS:
        delivered = {fs.key for fs in inside if c in fs.grabs}
        missing = sum(c in fs.missing for fs in inside) + (last + 1 - len(inside))
        assert missing == last + 1 - len(delivered)
    lost3 = sum(1 for k in range(last + 1) if (k + 1) % 50 == 0)
    counts = grouper.counts
    assert lost3 >= 2 and counts["cam3"].late == counts["cam3"].off_time == 0
    assert sum("cam3" in fs.missing for fs in inside) == lost3
    assert cams["cam4"].queue_drops > 5
    missing4 = sum("cam4" in fs.missing for fs in inside)
    assert missing4 == pytest.approx(cams["cam4"].queue_drops, abs=2)  # end effects only
    order = [g.counter for name, g in arrived if name == "cam4"]
    assert order == sorted(order)  # one camera's frames come in order ...
    keys_in_arrival = [g.counter for _, g in arrived]
    assert keys_in_arrival != sorted(keys_in_arrival)  # ... the cameras' frames interleave


@pytest.mark.medium
def test_timestamps_map_to_host_with_jitter_reported(camera_dataset):
    """Without PTP each camera's clock is mapped by its fastest delivery: cam1's 12.5 s
    offset disappears, and the report gives the receive latency and its jitter (~0.3 ms
    host jitter modelled: reported between 0.1 and 0.5 ms)."""
    cams = fakes(camera_dataset, ptp=False)
    cams.pop("cam4")  # the slow camera's queueing is not clock jitter
    grouper = Grouper(list(cams), 1 / RATE_HZ, "timestamp", tolerance=0.25, max_wait_s=0.05)
    sets = []
    for name, g in arrivals(cams):
        sets += grouper.add(name, g)
    sets += grouper.flush()
    for fs in sets:
        assert {g.counter for g in fs.grabs.values()} == {fs.key}
    rep = grouper.report()
    assert rep["cam1"]["clock"] == "camera"
    assert 0.1 < rep["cam1"]["latency_jitter_ms"] < 0.5
    assert sum(r["off_time"] for r in rep.values()) == 0


@pytest.mark.medium
def test_markers_of_complete_sets_unchanged(camera_dataset):
    """The tracker over the grouped sets (a view missing now and then) gives, in every
    complete set, the markers of the same exposures tracked with no frame lost
    (max difference <= 1e-6 mm; measured 4e-7: the refinement starts from the
    Kalman expectation, which the missing views change)."""
    cams = fakes(camera_dataset, ptp=False)
    _, sets = group(cams, "counter", False)
    rig = Rig.load(camera_dataset / "calibration.toml")
    layout = MarkerLayout.load(camera_dataset / "scene.toml")
    ref_tracker, live_tracker = Tracker(rig, layout), Tracker(rig, layout)
    ref = [ref_tracker.process({c: cams[c].read(k) for c in CAMS}, k / RATE_HZ)
           for k in range(sets[-1].key + 1)]
    worst, complete = 0.0, 0
    for fs in sets:
        r = live_tracker.process(fs.images, fs.key / RATE_HZ)
        if fs.missing:
            continue
        complete += 1
        a, b = r.points_world_mm, ref[fs.key].points_world_mm
        both = np.isfinite(a[:, 0]) & np.isfinite(b[:, 0])
        assert (np.isfinite(a[:, 0]) == np.isfinite(b[:, 0])).all()
        worst = max(worst, float(np.abs(a[both] - b[both]).max()))
    assert complete > 100
    assert worst <= 1e-6


def test_wanted_names_the_cameras_missing_from_the_oldest_set():
    """Grouper.wanted: every camera while no set waits; then those the oldest set lacks."""
    from irtrack.cameras.backend import Grab

    grouper = Grouper(["a", "b", "c"], 0.004, "counter", max_wait_s=1.0)
    assert grouper.wanted() == ["a", "b", "c"]
    image = np.zeros((2, 2), np.uint8)
    assert grouper.add("b", Grab(image, 7, None, 0.0, None)) == []
    assert grouper.wanted() == ["a", "c"]
    grouper.add("a", Grab(image, 3, None, 0.0, None))
    assert [fs.key for fs in grouper.add("c", Grab(image, 0, None, 0.0, None))] == [0]
    assert grouper.wanted() == ["a", "b", "c"]
