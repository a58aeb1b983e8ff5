"""Rigid bodies: any object with >= 3 markers found and tracked among unlabeled 3-D points
(docs/marker_sets.md; the marker-set file is irtrack.records.marker_set).

    uniqueness   is a set usable: symmetric (pose ambiguous, refused), too like another set
                 (identity ambiguous, warned)
    identify     identification with no prior: distance signatures, then a robust rigid fit
    pose_filter  constant-velocity filter of position and orientation; pose covariance
    track        BodyTracker: claims by prediction, identification, misfit and identity
    points       frame sets -> unlabeled 3-D points (irtrack-track's detection and
                 correspondence)
    create       a marker set from a static capture (irtrack-bodies create)
    outputs      the poses CSV, C3D of the body markers, the summary, Rerun axes and trails
"""
