"""The calibration's reported uncertainty on rendered rigs unlike the default: the coverage
study (benchmarks/calibration_coverage.py, rendered wand frames calibrated by
irtrack-calibrate --frames) on a few of its rigs."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "calibration_coverage.py"


@pytest.mark.slow
def test_rendered_rigs_intervals_contain_the_truth(tmp_path):
    """Rigs 0, 3 and 6 of the study (3-5 cameras, 640 x 512 to 800 x 600, 138-180 wand
    frames): every rig calibrates, and the centres' and rotations' 95 % intervals contain
    the truth at least 85 % of the time on these 36 + 36 coordinates (the study's 20 rigs:
    the issue's 90-98 %), with RMS error/std under 1.3 (measured: 100 % and 100 %, RMS 0.58
    and 0.66; the 20 rigs: 92.0 % and 94.6 %, RMS 1.08 and 0.94)."""
    out = tmp_path / "coverage.json"
    subprocess.run([sys.executable, str(SCRIPT), "--seeds", "0,3,6", "--json", str(out)],
                   check=True, capture_output=True, text=True)
    doc = json.loads(out.read_text())
    assert doc["failed"] == 0
    for name in ("centre", "rotation"):
        assert doc[name]["coverage"] >= 0.85, doc[name]
        assert doc[name]["rms_z"] < 1.3, doc[name]
