"""Object-mode tiles in compiled code: detection's numpy stages (irtrack.detect) on the
tiles of a frame set, one compiled call per frame set.

    tile_pixels   compiled reading of object-mode tiles: windows, unsent pixels modelled
    tile_centroid compiled centroid of one blob (the twin of centroid's numpy code)
    tile_set      a frame set's tiles laid out once for the compiled kernels
    tile_measure  the compiled centroid passes: blob models, warm start, imputation
    tile_kernel   the compiled tracking-window kernel of a whole frame set
    tile_search   the compiled full search of object frames (detect_object_frame's twin)
    tile_windows  detect_tile_windows, ObjectWindowTracker (object-mode tracking)
"""
