"""Brightness advice (irtrack.detect.brightness): saturated and merged counts per camera."""

import numpy as np

from irtrack.detect.brightness import brightness_report, format_report
from irtrack.detect.full_frame import detect_image
from irtrack.records.detections import Detections

from ._blobs import render


def test_brightness_report_counts_and_advice():
    """Saturated and merged counts per camera, and the direction of the advice."""
    rng = np.random.default_rng(12)
    bright = render((200, 200), np.array([[50.0, 50.0], [120.0, 60.0], [125.0, 62.5]]), 1.5,
                    900.0, rng)
    dim = render((200, 200), np.array([[50.0, 50.0]]), 1.5, 30.0, rng)
    ok = render((200, 200), np.array([[50.0, 50.0], [150.0, 150.0]]), 1.5, 150.0, rng)
    dets = [detect_image(bright, "camA"), detect_image(dim, "camB"), detect_image(ok, "camC"),
            detect_image(ok, "camC")]
    report = brightness_report(dets)
    a, b, c = report["camA"], report["camB"], report["camC"]
    assert a.n_saturated == a.n_blobs >= 2 and a.n_merged >= 1
    assert a.advice.startswith("lower")
    assert b.advice.startswith("raise") and b.n_blobs == 1
    assert c.n_frames == 2 and c.n_blobs == 4 and c.advice.startswith("ok")
    assert "camA" in format_report(report)
    empty = brightness_report([Detections.empty("camD")])["camD"]
    assert empty.n_blobs == 0 and "no blobs" in empty.advice
