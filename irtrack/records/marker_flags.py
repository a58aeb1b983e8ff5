"""Per-marker flags of a reconstructed frame set: uint8 bits, one word per marker.

Set by the tracker (irtrack.pipeline.tracker), written by the exporters as 'predicted|lost'
text, read by anyone filtering the markers CSV.
"""

MARKER_PREDICTED = 1  # no measurement this frame set: the tracker's prediction (gap bridged)
MARKER_FEW_VIEWS = 2  # seen by fewer than two cameras: position NaN
MARKER_TWO_VIEWS = 4  # measured by exactly two cameras (no redundancy)
MARKER_VIEW_REJECTED = 8  # at least one view was rejected as inconsistent
MARKER_LOST = 16  # not measured for longer than the gap limit (or never): position NaN
MARKER_FLAG_NAMES = {MARKER_PREDICTED: "predicted", MARKER_FEW_VIEWS: "few_views",
                     MARKER_TWO_VIEWS: "two_views", MARKER_VIEW_REJECTED: "view_rejected",
                     MARKER_LOST: "lost"}


def marker_flag_text(flags: int) -> str:
    """'predicted|few_views' style text of a marker flag word ('' when none)."""
    return "|".join(name for bit, name in MARKER_FLAG_NAMES.items() if int(flags) & bit)
