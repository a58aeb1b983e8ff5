"""Trigger groups: the cameras on one trigger grabbed in turn by one thread (acquisition =
"threads") or by the reader itself (acquisition = "reader"); counts and frame counters only,
never wall-clock speed."""

import pytest

from irtrack.cameras.backend import CameraSettings
from irtrack.cameras.fake import FakeCamera
from irtrack.cameras.folder import FolderCamera
from irtrack.cameras.groups import TriggerGroup, trigger_groups
from irtrack.cameras.live import LiveRig
from irtrack.cameras.rig_file import RigFile
from irtrack.cameras.sync import Grouper
from irtrack.records.errors import ConfigError

CAMS = [f"cam{i}" for i in range(5)]


def fake(dataset, name, rate_hz=250.0, trigger="line1", **extra):
    cam = FakeCamera(name, str(dataset / name))
    cam.open()
    cam.configure(CameraSettings(frame_rate_hz=rate_hz, trigger=trigger, extra=extra))
    cam.start()
    return cam


def folder(dataset, name, trigger="software"):
    cam = FolderCamera(name, str(dataset / name))
    cam.open()
    cam.configure(CameraSettings(frame_rate_hz=250.0, trigger=trigger))
    cam.start()
    return cam


def test_cameras_group_by_trigger_and_free_running_ones_alone(camera_dataset):
    """Two on line1, one on line2, two free-running: groups [cam0, cam1], [cam2], [cam3],
    [cam4] in the rig's order."""
    cams = {"cam0": fake(camera_dataset, "cam0"), "cam1": fake(camera_dataset, "cam1"),
            "cam2": fake(camera_dataset, "cam2", trigger="line2"),
            "cam3": folder(camera_dataset, "cam3", "free"),
            "cam4": folder(camera_dataset, "cam4", "free")}
    groups = trigger_groups(cams, 0.001, 4)
    assert [g.names for g in groups] == [["cam0", "cam1"], ["cam2"], ["cam3"], ["cam4"]]


@pytest.mark.medium
def test_rounds_take_every_frame_once_in_order_and_drops_stay_counted(camera_dataset):
    """Five fakes on modelled time (every frame ready at once), cam3 losing every 10th frame
    on its link, grabbed by one group, 4 frames per camera per round at most, until cam0
    gave 60: each camera's counters come in order, none twice; cam0-2 and cam4 give every
    exposure, cam3 all but the lost ones; one put per round (no camera behind); the
    Grouper's sets hold one exposure each and count exactly cam3's losses as missing."""
    cams = {c: fake(camera_dataset, c, **({"drop_every": 10} if c == "cam3" else {}))
            for c in CAMS}
    group = TriggerGroup(cams, 0.001, 4)
    puts, rounds = [], 0
    while sum(c == "cam0" for p in puts for c, _ in p) < 60:
        group.round(0.2, puts.append)
        rounds += 1
    assert len(puts) == rounds == 15
    frames = [f for p in puts for f in p]
    counters = {c: [g.counter for n, g in frames if n == c] for c in CAMS}
    for c in ("cam0", "cam1", "cam2", "cam4"):
        assert counters[c] == list(range(60))
    # cam3 lost exposure 59: it catches up to the lead with 60
    assert counters["cam3"] == [k for k in range(61) if (k + 1) % 10]
    grouper = Grouper(CAMS, 0.004, "counter", max_wait_s=1.0)
    sets = [fs for n, g in frames if g.counter < 60 for fs in grouper.add(n, g)]
    sets += grouper.flush()
    assert [fs.key for fs in sets] == list(range(60))
    assert all({g.counter for g in fs.grabs.values()} == {fs.key} for fs in sets)
    assert {c: grouper.counts[c].missing for c in CAMS} == {**dict.fromkeys(CAMS, 0),
                                                            "cam3": 6}


@pytest.mark.medium
def test_a_silent_lead_hands_over_and_a_camera_behind_holds_no_one(camera_dataset):
    """Three folder cameras on software trigger. Only cam1 and cam2 triggered: the round
    finds the lead cam0 silent, cam1 leads from then on, cam1's and cam2's frame 0 are put
    and cam0, waited for, gives nothing. Then cam0 triggered twice, the others
    once: cam1 leads with frame 1, cam0 catches up with frames 0 and 1."""
    cams = {c: folder(camera_dataset, c) for c in ("cam0", "cam1", "cam2")}
    group = TriggerGroup(cams, 0.01, 4)
    puts = []
    cams["cam1"].trigger()
    cams["cam2"].trigger()
    assert group.round(0.05, puts.append) == 2
    assert group.order == ["cam1", "cam0", "cam2"]
    assert [(c, g.counter) for p in puts for c, g in p] == [("cam1", 0), ("cam2", 0)]
    puts.clear()
    for c in ("cam0", "cam0", "cam1", "cam2"):
        cams[c].trigger()
    assert group.round(0.05, puts.append) == 4
    assert [(c, g.counter) for p in puts for c, g in p] == [
        ("cam1", 1), ("cam0", 0), ("cam0", 1), ("cam2", 1)]


def fake_rig(tmp_path, dataset, acquisition, rate_hz=100.0):
    """Five realtime fakes on line1 (cam3 losing every 10th frame, cam4 with 0.5 ms host
    jitter; frames decoded before the start), queues long enough that no stall of the test
    host drops a frame."""
    text = (f'[rig]\nframe_rate_hz = {rate_hz}\nqueue = 32\nacquisition = "{acquisition}"\n')
    for i, c in enumerate(CAMS):
        text += (f'[cameras.{c}]\nbackend = "fake"\npath = "{dataset / c}"\n'
                 f'trigger = "line1"\n[cameras.{c}.extra]\nrealtime = true\npreload = true\n'
                 f"seed = {i}\n"
                 + ("drop_every = 10\n" if c == "cam3" else "")
                 + ("host_jitter_us = 500.0\n" if c == "cam4" else ""))
    (tmp_path / "cameras.toml").write_text(text)
    return RigFile.load(tmp_path / "cameras.toml")


@pytest.mark.medium
@pytest.mark.parametrize("acquisition, threads", [("threads", 1), ("reader", 0)])
def test_live_rig_grabs_a_trigger_group_with_one_thread_or_none(camera_dataset, tmp_path,
                                                                acquisition, threads):
    """40 sets of five realtime fakes at 100 Hz through LiveRig: one grab thread for the
    group (threads) or none (reader); every set holds one exposure, the sets come in key
    order without a gap, cam3's lost frames (4 of 40) are its only missing views and no
    queue dropped a frame."""
    rig = fake_rig(tmp_path, camera_dataset, acquisition)
    with LiveRig(rig) as live:
        sets = list(live.frame_sets(max_sets=40))
        assert len(live._threads) == threads
        report = live.report()
    assert [fs.key for fs in sets] == list(range(40))
    assert all({g.counter for g in fs.grabs.values()} == {fs.key} for fs in sets)
    assert [fs.key for fs in sets if fs.missing] == [9, 19, 29, 39]
    assert all(fs.missing == ["cam3"] for fs in sets if fs.missing)
    assert sum(r["queue_drops"] for r in report.values()) == 0


def test_reader_acquisition_needs_one_trigger_and_counter_sync(camera_dataset, tmp_path):
    """acquisition = "reader" with two triggers, or with timestamp sync: one line naming the
    rule and the way out (acquisition = 'threads')."""
    path = tmp_path / "cameras.toml"
    base = "".join(f'[cameras.{c}]\nbackend = "fake"\npath = "{camera_dataset / c}"\n'
                   f'trigger = "{t}"\n' for c, t in (("cam0", "line1"), ("cam1", "line2")))
    path.write_text('[rig]\nacquisition = "reader"\n' + base)
    with pytest.raises(ConfigError, match=r"needs sync = 'counter' and every camera on one"
                       r" trigger .*trigger line1, line2\); set acquisition = 'threads'"):
        RigFile.load(path)
    path.write_text('[rig]\nacquisition = "reader"\nsync = "timestamp"\n'
                    + base.replace("line2", "line1"))
    with pytest.raises(ConfigError, match="found sync = 'timestamp'"):
        RigFile.load(path)
