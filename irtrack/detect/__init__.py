"""Detection: grey frames or object-mode tiles -> Detections (blobs, subpixel centroids).

One stage per module:

    levels        DetectorConfig; background, noise and threshold of a frame; image checks
    seeds         bright pixels, 2 x 2 opening, grouping into blobs, peak pixels
    centroid      windows around peaks, Newton-windowed centroid, Cramer-Rao bound
    merged        merged-LED test and multi-Gaussian split of the groups that need it
    full_frame    detect_image: one whole frame (acquisition)
    object_frame  detect_object_frame: the sparse tiles of an object-mode frame
    windows       tracking windows around predicted pixels (whole frames), WindowTracker
    tile_pixels   compiled reading of object-mode tiles: windows, unsent pixels modelled
    tile_centroid compiled centroid of one blob (the twin of centroid's numpy code)
    tile_set      a frame set's tiles laid out once for the compiled kernels
    tile_measure  the compiled centroid passes: blob models, warm start, imputation
    tile_kernel   the compiled tracking-window kernel of a whole frame set
    tile_search   the compiled full search of object frames (detect_object_frame's twin)
    tile_windows  detect_tile_windows, ObjectWindowTracker (object-mode tracking)
    brightness    saturated / merged blob counts per camera and what to change
"""
