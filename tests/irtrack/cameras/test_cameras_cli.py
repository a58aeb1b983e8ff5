"""irtrack-cameras check on a folder rig, and its bad input: one line, exit status 2."""

import json

import cv2
import pytest

from irtrack.cli.cameras import main


def folder_rig(dataset, path, cams=("cam0", "cam1")):
    path.write_text("[rig]\nframe_rate_hz = 50.0\n" + "".join(
        f'[cameras.{c}]\nbackend = "folder"\npath = "{dataset / c}"\ntrigger = "software"\n'
        for c in cams))
    return path


@pytest.mark.medium
def test_check_reports_every_camera_and_writes_thumbnails(camera_dataset, tmp_path, capsys):
    """check: per camera frames > 0, blobs seen (the wing's 27 LEDs, >= 20 per frame),
    0 drops, a saturated share in [0, 1), and a 320 px wide PNG thumbnail."""
    rig = folder_rig(camera_dataset, tmp_path / "cameras.toml")
    assert main(["check", "--rig", str(rig), "--seconds", "0.5", "--thumbnails",
                 str(tmp_path / "th"), "--json", str(tmp_path / "c.json")]) == 0
    doc = json.loads((tmp_path / "c.json").read_text())
    for cam in ("cam0", "cam1"):
        r = doc["cameras"][cam]
        assert r["frames"] > 0 and r["drops"] == 0 and r["blobs_mean"] >= 20
        assert 0 <= r["saturated_share"] < 1
        thumb = cv2.imread(r["thumbnail"], cv2.IMREAD_UNCHANGED)
        assert thumb.shape[1] == 320
    out = capsys.readouterr().out
    assert "cam0" in out and "saturated_%" in out


@pytest.mark.parametrize("argv, words", [
    (["record", "--rig", "missing.toml", "--frames", "3", "--out", "R"], "missing.toml"),
    (["node", "--rig", "RIG", "--camera", "cam0", "--to", "nohost"], "--to 'nohost'"),
    (["node", "--rig", "RIG", "--camera", "cam9", "--to", "127.0.0.1:9"], "no camera 'cam9'"),
    (["record", "--rig", "RIG", "--frames", "0", "--out", "R"], "--frames"),
    (["record", "--rig", "RIG", "--frames", "2", "--out", "FULL"], "is not empty"),
    (["rig", "--emulate", "/nonexistent", "--out", "r.toml"], "/nonexistent"),
    (["bogus"], "invalid choice"),
])
@pytest.mark.medium
def test_bad_input_is_one_line_and_status_2(argv, words, camera_dataset, tmp_path, capsys,
                                            monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder_rig(camera_dataset, tmp_path / "RIG")
    (tmp_path / "FULL").mkdir()
    (tmp_path / "FULL" / "keep.txt").write_text("mine")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("irtrack-cameras: error: ")
    assert words in err[0], err[0]
    assert (tmp_path / "FULL" / "keep.txt").read_text() == "mine"
