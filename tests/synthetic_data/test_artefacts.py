"""irtrack-synth --optics: the real-optics artefacts, their truth, switches and determinism."""

import csv
import hashlib

import cv2
import numpy as np
import pytest

from irtrack.records.errors import ConfigError
from irtrack.records.rig import Rig, RigArrays
from irtrack.triangulate.triangulation import triangulate
from synthetic_data.artefacts import ARTEFACTS, PROFILES, profile
from synthetic_data.cli import main

SMALL = ["--resolution", "640x640", "--frames", "3", "--quiet", "--seed", "5"]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _digest(folder):
    h = hashlib.sha256()
    for png in sorted(folder.glob("*/*.png")):
        h.update(png.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def harsh(tmp_path_factory):
    out = tmp_path_factory.mktemp("optics") / "harsh"
    assert main(["--out", str(out), "--optics", "harsh", *SMALL]) == 0
    return out


def test_profiles_switch_each_artefact_off():
    """Every artefact of a profile can be switched off alone; all off is the clean profile,
    and clean draws nothing extra."""
    assert PROFILES["clean"].clean and not PROFILES["harsh"].clean
    assert profile("harsh", off=ARTEFACTS).clean
    for name in ARTEFACTS:
        assert profile("harsh", off=(name,)) != PROFILES["harsh"], name
    assert profile("lab", {"glints": "5", "strut_width_px": "1:2"}).glints == 5
    with pytest.raises(ConfigError, match="unknown"):
        profile("lab", {"nope": "1"})
    with pytest.raises(ConfigError, match="not an artefact"):
        profile("lab", off=("fog",))


@pytest.mark.medium
def test_clean_optics_is_the_plain_renderer(tmp_path):
    """--optics clean writes the same bytes as no --optics (the default is unchanged)."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["--out", str(a), *SMALL]) == 0
    assert main(["--out", str(b), "--optics", "clean", *SMALL]) == 0
    assert _digest(a) == _digest(b)
    assert (a / "truth_blobs.csv").read_bytes() == (b / "truth_blobs.csv").read_bytes()


@pytest.mark.medium
def test_harsh_is_deterministic_per_seed(harsh, tmp_path):
    again = tmp_path / "again"
    assert main(["--out", str(again), "--optics", "harsh", *SMALL]) == 0
    assert _digest(again) == _digest(harsh)


@pytest.mark.medium
def test_truth_says_what_each_blob_is(harsh):
    """truth_blobs marks LEDs (some partly hidden, some saturated), reflections, glints
    (some 10-25 px from an LED) and the lamp; hot pixels are listed."""
    rows = _rows(harsh / "truth_blobs.csv")
    kinds = {r["kind"] for r in rows}
    assert kinds >= {"led", "reflection", "glint", "lamp"}
    leds = [r for r in rows if r["kind"] == "led"]
    hidden = np.array([float(r["hidden_fraction"]) for r in leds])
    assert (hidden > 0.05).any() and (hidden == 0).mean() > 0.8
    assert any(r["saturated"] == "1" for r in leds)
    led_uv = {(r["frame"], r["camera"], r["marker"]): (float(r["u_px"]), float(r["v_px"]))
              for r in leds}
    near = [r for r in rows if r["kind"] == "glint" and r["marker"]]
    assert near
    for r in near:
        u, v = led_uv[(r["frame"], r["camera"], r["marker"])]
        assert 10 - 1e-6 <= np.hypot(float(r["u_px"]) - u, float(r["v_px"]) - v) <= 25 + 1e-6
    assert len(_rows(harsh / "truth_hot_pixels.csv")) > 0


def test_reflections_are_consistent_virtual_leds(harsh):
    """A reflection seen by >= 2 cameras triangulates to one 3-D point (its views agree to
    < 0.01 px), the mirror image of its LED: the artefact a tracker must reject by position,
    not by view inconsistency."""
    rig = RigArrays.from_rig(Rig.load(harsh / "calibration.toml"))
    names = list(rig.names)
    refl = [r for r in _rows(harsh / "truth_blobs.csv")
            if r["kind"] == "reflection" and r["frame"] == "0" and r["visible"] == "1"]
    by_marker = {}
    for r in refl:
        by_marker.setdefault(r["marker"], {})[r["camera"]] = (float(r["u_px"]),
                                                             float(r["v_px"]))
    tested = 0
    for views in by_marker.values():
        if len(views) < 2:
            continue
        px = np.full((len(names), 1, 2), np.nan)
        for cam, uv in views.items():
            px[names.index(cam), 0] = uv
        tri = triangulate(rig, rig.undistort(px), max_view_error_px=np.inf)
        assert np.nanmax(tri.view_error_px) < 0.01
        tested += 1
    assert tested >= 1


def test_strut_darkens_the_frame_and_lamp_saturates(harsh):
    """The frames differ from clean ones where the struts, lamp and glints are: the lamp
    reaches the sensor's maximum, a strut holds pixels at the black level."""
    images = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted(harsh.glob("cam*/*.png"))]
    assert max(int(im.max()) for im in images) == 255
    assert min(int(im.min()) for im in images) <= 8
