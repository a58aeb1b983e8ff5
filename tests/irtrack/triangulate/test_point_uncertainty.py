"""The tracked markers' reported uncertainty against the truth: the covariance of a triangulated
point from its views (irtrack.triangulate.uncertainty) and the noise pooled from the residuals,
through the Tracker (FrameResult.position_cov_mm2)."""

import numpy as np
import pytest
from scipy import stats

from irtrack.pipeline.tracker import Tracker
from irtrack.records.detections import Detections
from synthetic_data.smartx_rig import default_rig
from synthetic_data.wing import WingMotion, default_layout, marker_positions_world

RATE_HZ = 250


def _detections(rig, X, sigma_px, rng, drop=None):
    """Per camera: the projections + N(0, sigma_px^2) per axis (camera `drop` sees nothing)."""
    px = rig.project(X) + rng.normal(0.0, sigma_px, (len(rig), len(X), 2))
    one = np.ones(len(X))
    out = [Detections(cam.name, px[c], 12 * one, 150 * one, one, np.zeros(len(X), np.uint8))
           for c, cam in enumerate(rig)]
    if drop is not None:
        out[drop] = Detections(rig.names[drop], np.zeros((0, 2)), *(np.zeros(0),) * 3,
                               np.zeros(0, np.uint8))
    return out


def _track(sigma_px: float, n_sets: int, seed: int, drop_from: int | None = None):
    """z = error / reported std per axis of every measured marker, the pooled sigma per set,
    and the Mahalanobis distances (3 dof)."""
    rig, layout = default_rig(), default_layout()
    tracker = Tracker(rig, layout)
    rng = np.random.default_rng(seed)
    z, sig, d2 = [], [], []
    for k in range(n_sets):
        t = k / RATE_HZ
        X = marker_positions_world(layout, 3.0 * np.sin(3.0 * t + np.arange(12)),
                                   WingMotion().pose_at(t))
        drop = 1 if drop_from is not None and k >= drop_from else None
        res = tracker.process(_detections(rig, X, sigma_px, rng, drop), t)
        if k < 5:  # acquisition
            continue
        m = res.measured
        e = res.points_world_mm[m] - X[m]
        cov = res.position_cov_mm2[m]
        z.append(e / res.position_std_mm[m])
        d2.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(cov), e))
        sig.append(res.sigma_px)
    return np.concatenate(z).ravel(), np.array(sig), np.concatenate(d2)


@pytest.mark.medium
def test_reported_marker_std_covers_the_truth():
    """5 cameras, 27 markers, 0.03 px per-axis centroid noise, 150 frame sets: the pooled
    sigma is the noise within 5 % (its mean; measured 0.0300), the 95 % intervals of x, y, z
    contain the truth 93-97 % of the time (measured 95.1 % of 11 745), RMS of error/std
    0.9-1.1 (measured 1.00), and the Mahalanobis distances follow chi^2(3) (KS p > 1e-3;
    measured 0.88).
    A covariance off by x1.2 puts the coverage at 90 % or 98 %: outside."""
    z, sig, d2 = _track(0.03, 150, seed=4)
    assert abs(sig.mean() / 0.03 - 1) < 0.05
    inside = np.mean(np.abs(z) < 1.959964)
    assert 0.93 <= inside <= 0.97, inside
    assert 0.9 < np.sqrt(np.mean(z * z)) < 1.1
    assert stats.kstest(d2, stats.chi2(3).cdf).pvalue > 1e-3


@pytest.mark.medium
def test_fewer_views_report_more_uncertainty_and_still_cover():
    """cam1 goes dark after 20 sets: the markers are solved from 4 views, the geometric part
    of their reported uncertainty (sqrt(trace cov) / sigma_px, median over markers) grows by
    > 10 % (measured 1.008 -> 1.205), and the coverage stays in 93-97 % (measured 94.9 %)."""
    rig, layout = default_rig(), default_layout()
    tracker = Tracker(rig, layout)
    rng = np.random.default_rng(5)
    geometry = []
    for k in range(40):
        t = k / RATE_HZ
        X = marker_positions_world(layout, 3.0 * np.sin(3.0 * t + np.arange(12)),
                                   WingMotion().pose_at(t))
        res = tracker.process(_detections(rig, X, 0.03, rng, 1 if k >= 20 else None), t)
        spread = np.sqrt(np.trace(res.position_cov_mm2, axis1=1, axis2=2))
        geometry.append(np.nanmedian(spread) / res.sigma_px)
    assert np.median(geometry[25:]) > 1.1 * np.median(geometry[5:20])
    z, _, _ = _track(0.03, 150, seed=6, drop_from=10)
    inside = np.mean(np.abs(z) < 1.959964)
    assert 0.93 <= inside <= 0.97, inside
