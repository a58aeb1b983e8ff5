"""Live cameras in the loop and in continuous calibration, on the hardware-in-the-loop plant's
simulated cameras (backend "plant"), which see the wing the servo link moves:
irtrack-run --sensor cameras, irtrack-track --rig --recalibrate."""

import json

import numpy as np
import pytest

from irtrack.cli.cameras import main as cameras_main
from irtrack.cli.run import main as run_main
from irtrack.cli.track import main as track_main


@pytest.fixture
def plant_rig(tmp_path):
    rig = tmp_path / "plant.toml"
    assert cameras_main(["rig", "--plant", "--out", str(rig)]) == 0
    return rig, rig.with_suffix(".calibration.toml"), rig.with_suffix(".scene.toml")


@pytest.mark.slow
def test_loop_closed_on_the_plant_cameras_tracks_the_reference_and_counts_drops(plant_rig,
                                                                               tmp_path,
                                                                               capsys):
    """9 s of real time at omega 3 with IM-NDI, everything in one process (plant, renderer,
    5 grab threads, tracker, loop: one GIL). Claims, with tolerances wide for a loaded host:
    - the loop closes through the cameras: RMS tracking error < 2.2 mm (measured 0.15 mm on
      a host at load ~3, 1.76 mm at load ~8 where 55 % of the frames were lost behind the
      host and the measurements were 26 ms old at P50; an output that stays at 0: 2.83 mm);
    - the cameras measure the plant: z error vs the plant's true z < 0.5 mm RMS (0.02 mm at
      load ~3, 0.20 mm at load ~8: the tracker bridging the lost frames);
    - every lost frame is counted: per camera frames + drops is one total for the rig (the
      sets spanned), it covers every frame the plant exposed (rendered + skipped) to 3 %,
      and the drops include the frames the plant skipped behind the frame rate."""
    rig, cal, scene = plant_rig
    out = tmp_path / "r.json"
    rc = run_main(["--sensor", "cameras", "--rig", str(rig), "--calibration", str(cal),
                   "--scene", str(scene), "--servo-link", "sim", "--omega", "3",
                   "--duration-s", "9", "--disturbance", "off", "--json", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["sensor"] == "cameras" and doc["real_time"] is True
    assert doc["rms_mm"] < 2.2
    assert doc["plant"]["vision_rms_mm"] < 0.5
    assert doc["link"]["far_end"]["lost"] == 0 and doc["link"]["send_errors"] == 0
    cams = doc["cameras"]["per_camera"]
    assert len(cams) == 5
    totals = [c["frames"] + c["drops"] for c in cams.values()]
    exposed = doc["plant"]["frames_rendered"] + doc["plant"]["skipped_frames"]
    assert max(totals) - min(totals) <= 8  # sets still pending at the end
    assert abs(max(totals) - exposed) <= 0.03 * exposed
    assert all(c["drops"] >= doc["plant"]["skipped_frames"] - 8 for c in cams.values())
    assert doc["cameras"]["latency_ms_p50"] > 0
    text = capsys.readouterr().out
    assert "exposure-to-shape latency" in text and "vision z error vs the plant" in text


@pytest.mark.parametrize("argv, message", [
    (["--sensor", "cameras", "--servo-link", "sim"], "--sensor cameras needs --rig"),
    (["--sensor", "model", "--rig", "r.toml"], "--rig applies to --sensor cameras only"),
    (["--sensor", "cameras", "--rig", "r.toml", "--calibration", "c.toml", "--servo-link",
      "sim", "--seeds", "2"], "--seeds does not apply to --sensor cameras"),
])
def test_irtrack_run_cameras_bad_input_is_one_line(argv, message, capsys):
    assert run_main(argv) == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


def test_servo_link_sim_needs_the_plant_cameras(plant_rig, tmp_path, capsys):
    """--servo-link sim with a rig of other cameras: one line, before a camera is opened."""
    _, cal, _ = plant_rig
    rig = tmp_path / "folders.toml"
    rig.write_text("".join(f'[cameras.cam{i}]\nbackend = "folder"\npath = "D/cam{i}"\n'
                           for i in range(5)))
    assert run_main(["--sensor", "cameras", "--rig", str(rig), "--calibration", str(cal),
                     "--servo-link", "sim", "--duration-s", "9"]) == 2
    assert "--servo-link sim drives the simulated plant" in capsys.readouterr().err


def test_plant_rig_refuses_a_bad_device(tmp_path, capsys):
    assert cameras_main(["rig", "--plant", "tcp://x", "--out", str(tmp_path / "r.toml")]) == 2
    assert "expected sim or udp://HOST:PORT" in capsys.readouterr().err
    assert not (tmp_path / "r.toml").exists()


@pytest.mark.slow
def test_live_recalibration_re_estimates_the_bumped_camera(plant_rig, tmp_path, capsys):
    """irtrack-track --rig ... --recalibrate on the plant's cameras (the wing at neutral, its
    box moving), host-paced (trigger = "software": every one of the 900 frames on any host),
    cam2 knocked 0.5 deg about (0.3, 1, 0.2) 1 s in: cam2 alone re-estimated, turned 0.5 deg
    (measured 0.4997 +- 0.0006); the written calibration has cam2 within 0.05 deg of the
    knocked pose and the other cameras as they were."""
    from irtrack.records.rig import Rig
    from synthetic_data.smartx_rig import bumped_rig

    rig, cal, scene = plant_rig
    text = rig.read_text()
    assert text.count('trigger = "line1"') == 5
    rig.write_text(text.replace('trigger = "line1"', 'trigger = "software"')
                   + "[cameras.cam2.extra]\nbump_deg = 0.5\nbump_at_s = 1.0\n")
    out, doc_path = tmp_path / "recal.toml", tmp_path / "t.json"
    assert track_main(["--rig", str(rig), "--calibration", str(cal), "--scene", str(scene),
                       "--frames-max", "900", "--recalibrate", str(out), "--json",
                       str(doc_path), "--quiet"]) == 0, capsys.readouterr().err
    doc = json.loads(doc_path.read_text())
    assert all(c["frames"] == 900 and c["drops"] == 0 for c in doc["live_cameras"].values())
    changes = doc["calibration_changes"]
    assert [c["camera"] for c in changes] == ["cam2"]
    assert abs(changes[0]["rotation_deg"] - 0.5) < 0.05
    old, new = Rig.load(cal), Rig.load(out)
    axis = np.array([0.3, 1.0, 0.2])
    knocked = bumped_rig(old, {"cam2": (axis / np.linalg.norm(axis), 0.5)})["cam2"]
    turn = new["cam2"].R_camera_from_world @ knocked.R_camera_from_world.T
    assert np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) < 0.05
    for name in ("cam0", "cam1", "cam3", "cam4"):
        assert np.array_equal(new[name].R_camera_from_world, old[name].R_camera_from_world)


@pytest.mark.medium
def test_plant_cameras_on_a_udp_port_take_the_servo_lines_sent_there():
    """A plant on udp://127.0.0.1:0 (a free port): 20 servo lines sent to its port are
    received and applied by its receiver, and every camera gets the frames it renders."""
    import time

    from irtrack.cameras.backend import CameraSettings
    from irtrack.closedloop.realtime.plant_cameras import PlantCamera
    from irtrack.links.servo_link import UdpServoSender

    cams = [PlantCamera(f"cam{i}", "udp://127.0.0.1:0") for i in range(5)]
    for cam in cams:
        cam.open()
        cam.configure(CameraSettings(trigger="line1"))
    feed = cams[0].feed
    try:
        cams[0].start()
        with UdpServoSender("127.0.0.1", feed.listener.port) as link:
            for _ in range(20):
                link.send(np.full(12, 2.0))
                time.sleep(0.01)
        grabs = [cam.grab(timeout_s=5.0) for cam in cams]
        t0 = time.monotonic()
        while feed.hil.receiver.stats.accepted < 20 and time.monotonic() - t0 < 5:
            time.sleep(0.01)
        assert feed.hil.receiver.stats.accepted == 20
        assert all(g is not None and g.counter == grabs[0].counter for g in grabs)
    finally:
        for cam in cams:
            cam.close()


@pytest.mark.medium
def test_plant_cameras_of_one_plant_share_its_settings():
    from irtrack.cameras.backend import CameraSettings, SettingRefused
    from irtrack.closedloop.realtime.plant_cameras import PlantCamera

    a, b = PlantCamera("cam0", "sim"), PlantCamera("cam1", "sim")
    a.open(), b.open()
    try:
        a.configure(CameraSettings(trigger="line1"))
        with pytest.raises(SettingRefused, match="camera cam1 .*refuses mode = 'grayscale'"):
            b.configure(CameraSettings(trigger="line1", extra={"mode": "grayscale"}))
        with pytest.raises(SettingRefused, match="camera cam1 .*share one trigger"):
            b.configure(CameraSettings(trigger="software"))
    finally:
        a.close(), b.close()


@pytest.mark.medium
def test_a_host_paced_plant_renders_a_frame_per_trigger_and_takes_no_servo_link():
    """trigger = "software": frame k comes only once every camera was triggered k + 1 times,
    none is skipped, and a servo link into that plant is refused in one line."""
    from irtrack.cameras.backend import CameraSettings
    from irtrack.closedloop.realtime.plant_cameras import PlantCamera
    from irtrack.records.errors import ConfigError

    cams = [PlantCamera(f"cam{i}", "sim") for i in range(5)]
    for cam in cams:
        cam.open()
        cam.configure(CameraSettings(trigger="software"))
    try:
        cams[0].start()
        for k in range(3):
            for cam in cams[:4]:
                cam.trigger()
            assert cams[0].grab(timeout_s=0.3) is None  # cam4 not triggered yet
            cams[4].trigger()
            assert [cam.grab(timeout_s=5.0).counter for cam in cams] == [k] * 5
        assert cams[0].feed.skipped == 0
        with pytest.raises(ConfigError, match="host-paced.*trigger = 'line1'"):
            cams[0].feed.link()
    finally:
        for cam in cams:
            cam.close()
