"""Fixtures shared by the tests of irtrack's stages."""

import numpy as np
import pytest

from irtrack.records.rig import RigArrays
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import default_layout, marker_positions_world


@pytest.fixture(scope="module")
def rig_scene():
    """The default rig, its RigArrays, the wing's 27 markers (12 z values in -5..5 mm) [mm],
    its distortion rows: (RigArrays, X (27, 3), dist_rows (5, 5), Rig)."""
    rig = default_rig()
    ra = RigArrays.from_rig(rig)
    X = marker_positions_world(default_layout(), np.linspace(-5, 5, 12))
    return ra, X, ra.dist_rows, rig
