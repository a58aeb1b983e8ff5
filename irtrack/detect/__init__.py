"""Detection: grey frames or object-mode tiles -> Detections (blobs, subpixel centroids).

One stage per module:

    levels        DetectorConfig; background, noise and threshold of a frame; image checks
    seeds         bright pixels, 2 x 2 opening, grouping into blobs, peak pixels
    centroid      windows around peaks, Newton-windowed centroid, Cramer-Rao bound
    merged        merged-LED test and multi-Gaussian split of the groups that need it
    full_frame    detect_image: one whole frame (acquisition)
    object_frame  detect_object_frame: the sparse tiles of an object-mode frame
    windows       tracking windows around predicted pixels (whole frames), WindowTracker
    frame_kernel  the windows and the full search's centroids in compiled code
    tiles/        the same on object-mode tiles in compiled code (its own index)
    brightness    saturated / merged blob counts per camera and what to change
"""
