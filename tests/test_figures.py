"""scripts/figures.py: the whole-wing table is read from the command's JSON, not copied."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _figures():
    spec = importlib.util.spec_from_file_location("figures", ROOT / "scripts" / "figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cell(controller, rms, improvement=None):
    return {"controller": controller, "shape": "wave", "disturbed": False, "rms_mm": rms,
            "rms_mm_ci95": [rms - 0.01, rms + 0.01], "rms_improvement_pct": improvement,
            "rms_improvement_pct_ci95": None if improvement is None else [improvement - 1,
                                                                          improvement + 1],
            "total_variation_deg_s": 10.0, "reversals_per_s": 1.5, "diverged_runs": 0,
            "at_limit_pct": 0.0}


def test_the_whole_wing_table_pairs_the_gain_by_seed():
    runs = [{"controller": c, "shape": "wave", "disturbed": False, "seed": s, "rms_mm": rms}
            for s, offset in ((0, 0.0), (1, 0.1), (2, 0.2))
            for c, rms in (("multivariable", 0.1 + offset), ("decentralised", 0.3 + offset),
                           ("ff", 1.0))]
    doc = {"seeds": [0, 1, 2], "plant": "synthetic_data/plant.toml", "runs": runs,
           "grid": [_cell("ff", 1.0), _cell("multivariable", 0.2, 80.0),
                    _cell("decentralised", 0.4, 60.0)]}
    lines = _figures().whole_wing_md(doc)
    row = next(line for line in lines if line.startswith("| wave | no |"))
    cols = [c.strip() for c in row.strip("|").split("|")]
    # FF, multivariable, decentralised RMS; improvement; gain over decentralised paired by
    # seed: every seed 0.2 mm, so the interval is [0.2, 0.2] although the RMS spread is 0.2
    assert cols[2:5] == ["1.000 [0.990, 1.010]", "0.200 [0.190, 0.210]", "0.400 [0.390, 0.410]"]
    assert cols[5] == "80.0 [79.0, 81.0]"
    assert cols[6] == "0.200 [0.200, 0.200]"
    assert cols[7] == "n/a"  # no decentralised-tuned runs
