"""The calibration package needs irtrack only: synthetic_data is imported by the
--demo code path alone (DESIGN.md: dependencies point one way)."""

import subprocess
import sys

BLOCK = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "synthetic_data" or name.startswith("synthetic_data."):
            raise ImportError(f"blocked: {name}")
        return None
sys.meta_path.insert(0, Block())
"""


def test_calibration_imports_without_synthetic_data():
    code = BLOCK + """
import calibration.calibrate, calibration.cli, calibration.report, calibration.world
import calibration.initialise, calibration.bundle, calibration.sightings
import calibration.demo  # importable too: it loads synthetic_data only when run
from calibration.cli import main
sys.exit(main(["--detections", "/nonexistent.csv", "-o", "/tmp/x.toml", "-q"]))
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 2, run.stderr
    assert "cannot read sightings CSV" in run.stderr
    assert "blocked" not in run.stderr


def test_demo_needs_synthetic_data():
    code = BLOCK + """
from calibration.cli import main
main(["--demo", "-o", "/tmp/x.toml", "-q"])
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "blocked: synthetic_data" in run.stderr
