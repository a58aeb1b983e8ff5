"""Tracking: labeled markers over time.

    labeling       label_acquire (the wing-box triad labels itself, a rigid fit places
                   the rest), assign_3d (points to predictions, gated, one-to-one)
    kalman         MarkerKalman: constant-velocity filters batched over markers, and
                   FilterpyMarkers (filterpy's, the reference)
    camera_health  each camera's reprojection residuals over a window: a bumped camera
    recalibration  a moved camera re-estimated from the markers the others track
"""
