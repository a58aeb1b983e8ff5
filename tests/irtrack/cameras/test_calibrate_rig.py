"""irtrack-calibrate --rig: wand sightings grabbed live with coverage feedback, saved beside
the calibration; calibrating from the saved sightings gives the same rig."""

import json

import numpy as np
import pytest

from calibration.cli import main as calibrate_main
from irtrack.cameras.coverage import GRID, Coverage
from irtrack.records.rig import Rig


def test_coverage_counts_regions_and_names_the_empty_ones():
    """Sightings in the left half only: the right half's regions are named as needing more."""
    cov = Coverage({"cam0": (400, 400)})
    u = np.tile(np.linspace(5, 195, 10), 40)
    v = np.repeat(np.linspace(5, 395, 40), 10)
    cov.add("cam0", np.stack([u, v], axis=1))
    rep = cov.report()["cam0"]
    assert rep["sightings"] == 400 and rep["covered_share"] == 0.5
    assert len(rep["needs_more"]) == GRID * GRID // 2
    assert all("right" in r for r in rep["needs_more"]) and not cov.enough()


@pytest.mark.slow
def test_calibrate_rig_saves_the_sightings_it_used(tmp_path, capsys):
    """A 4-camera wand dataset played by folder cameras: --rig calibrates (exit 0), prints a
    coverage line per camera, saves <output>.sightings.csv; --detections of that CSV gives
    the same cameras (matrices within 1e-4 px: the CSV keeps 6 decimals of each centroid;
    measured 1.3e-5 px)."""
    from synthetic_data.dataset import DatasetConfig, write_dataset

    data = tmp_path / "wand"
    write_dataset(DatasetConfig(out_dir=data, n_frames=60, fps=25.0, scenario="wand",
                                n_cameras=4, resolution=(640, 512), ground_frames=0,
                                wand_offsets_mm=(0.0, 100.0, 250.0)), progress=False)
    names = [f"cam{i}" for i in range(4)]
    rig = tmp_path / "cameras.toml"
    rig.write_text("[rig]\nframe_rate_hz = 25.0\n" + "".join(
        f'[cameras.{c}]\nbackend = "folder"\npath = "{data / c}"\ntrigger = "software"\n'
        for c in names))
    common = ["--wand", "0,100,250", "--focal-px", "auto", "--image-size", "640x512",
              "--min-shared", "20", "--no-progress"]
    live, js = tmp_path / "live.toml", tmp_path / "live.json"
    assert calibrate_main(["--rig", str(rig), "-o", str(live), "--json", str(js),
                           *common]) == 0
    err = capsys.readouterr().err
    assert all(f"{c}: " in err and "regions covered" in err for c in names)
    cov = json.loads(js.read_text())["rig_coverage"]
    assert sorted(cov) == names and all(c["sightings"] > 0 for c in cov.values())
    saved = tmp_path / "live.toml.sightings.csv"
    again = tmp_path / "again.toml"
    assert calibrate_main(["--detections", str(saved), "-o", str(again), "-q", *common]) == 0
    for a, b in zip(Rig.load(live), Rig.load(again), strict=True):
        assert np.allclose(a.matrix, b.matrix, rtol=0, atol=1e-4)
