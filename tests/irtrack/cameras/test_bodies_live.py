"""irtrack-track --bodies on live cameras: a folder rig (each camera playing its folder of a
bodies dataset on software trigger) gives the poses of the same frames tracked from the
folder, and the JSON reports the cameras' frames and drops."""

import csv
import json

import numpy as np
import pytest

from irtrack.cli.track import main as track_main


@pytest.mark.medium
def test_bodies_on_live_cameras_equal_the_folder_run(bodies_dataset, folder_rig, tmp_path):
    """6 frame sets of 4 bodies at 1024 x 1024 px: every pose of the live run equals the
    folder run's to 1e-6 mm (the same frames at the same rate: the same tracker input);
    0 drops per camera."""
    data = bodies_dataset
    rig = folder_rig(data)
    common = ["--calibration", str(data / "calibration.toml"), "--bodies", str(data / "bodies"),
              "--quiet"]
    assert track_main(["--frames", str(data), "--poses", str(tmp_path / "F.csv"), *common]) == 0
    assert track_main(["--rig", str(rig), "--poses", str(tmp_path / "L.csv"), "--json",
                       str(tmp_path / "L.json"), *common]) == 0
    rows = [list(csv.DictReader(open(tmp_path / n, newline=""))) for n in ("F.csv", "L.csv")]
    assert len(rows[0]) == len(rows[1]) == 24
    for f, g in zip(*rows, strict=True):
        assert (f["frame"], f["body"], f["status"]) == (g["frame"], g["body"], g["status"])
        if f["status"] == "tracked":
            a = np.array([float(f[k]) for k in ("x_mm", "y_mm", "z_mm")])
            b = np.array([float(g[k]) for k in ("x_mm", "y_mm", "z_mm")])
            assert np.abs(a - b).max() < 1e-6
    doc = json.loads((tmp_path / "L.json").read_text())
    assert doc["drops"] == {f"cam{i}": 0 for i in range(5)}
    assert all(c["frames"] == 6 for c in doc["live_cameras"].values())
