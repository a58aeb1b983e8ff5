"""Tracked rigid bodies (irtrack.bodies) as NatNet: one rigid body per marker set.

Streaming ids 1..N in the order of the sets (load_sets: by file name); the marker set
"bodies" holds every body's rigid markers, body after body, at their fitted points (NaN
where unused), labeled with the body's id; each rigid body carries its pose (the pivot),
the mean marker error and the tracking-valid flag (irtrack.bodies.track: status
"tracked").
"""

from __future__ import annotations

import numpy as np

from irtrack.bodies.track import BodyFrameResult
from irtrack.links.natnet.model import BodyState, RigidBodyModel, Stamps, StreamFrame, StreamModel
from irtrack.records.marker_set import MarkerSet

MARKER_SET_NAME = "bodies"


def bodies_model(sets: list[MarkerSet]) -> StreamModel:
    """The stream model of the sets' rigid parts."""
    rigid = [s.rigid_part() for s in sets]
    bodies = tuple(RigidBodyModel(s.name, i + 1, s.names, s.body_mm - s.pivot_mm)
                   for i, s in enumerate(rigid))
    return StreamModel(MARKER_SET_NAME, tuple(f"{s.name}/{m}" for s in rigid for m in s.names),
                       bodies=bodies)


def bodies_frame(result: BodyFrameResult, frame_number: int, stamps: Stamps) -> StreamFrame:
    """The stream frame of one BodyTracker result."""
    markers, states = [], []
    for b in result.bodies:
        k = b.point_of_marker
        pts = np.full((len(k), 3), np.nan)
        if b.valid:
            pts[k >= 0] = result.points_world_mm[k[k >= 0]]
            states.append(BodyState(b.position_mm, b.R_world_from_body, b.mean_error_mm))
        else:
            states.append(BodyState(None, None, np.nan))
        markers.append(pts)
    markers = np.concatenate(markers) if markers else np.zeros((0, 3))
    used = np.isfinite(markers[:, 0])
    taken = {int(j) for b in result.bodies if b.valid for j in b.point_of_marker if j >= 0}
    free = [i for i in range(len(result.points_world_mm)) if i not in taken]
    return StreamFrame(int(frame_number), markers, np.zeros(len(markers), np.uint8),
                       np.where(used, 0.0, np.nan), result.points_world_mm[free], None, None,
                       np.nan, stamps, body_states=tuple(states))


def body_tracking(rig, sets: list[MarkerSet], fps: float):
    """A function (images, frame number, stamps) -> StreamFrame that finds and tracks the
    bodies as irtrack-track --bodies does (time_s = frame / fps)."""
    from irtrack.bodies.points import PointFinder
    from irtrack.bodies.track import BodyTracker

    finder, tracker = PointFinder(rig), BodyTracker(sets)

    def track(images, number: int, stamps: Stamps) -> StreamFrame:
        result = tracker.process(finder.find(images).points_world_mm, number / fps)
        return bodies_frame(result, number, stamps)

    return track
