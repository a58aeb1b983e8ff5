"""Shared records: the data every stage reads and writes. Imports nothing else of irtrack.

    errors        IrtrackError and its kinds (one line naming the problem and the fix)
    values        checked numbers and strings of TOML tables
    file_safety   load_toml, read_text (one error per failure), atomic_write and its checks
    camera        Camera: pinhole + OpenCV distortion, pose, projection; its TOML table
    camera_kernels  compiled projection and undistortion of a rig (RigArrays')
    rig           Rig (ordered cameras, the anipose TOML) and RigArrays (stacked arrays)
    frames        ObjectFrame and frame sets (object-mode tiles, grey frames)
    detections    Detections: one camera's blobs (centroids, sizes, flags)
    markers       MarkerLayout: marker names, F_B coordinates and roles (scene.toml)
    marker_flags  the MARKER_* bits of a tracked marker
    marker_set    MarkerSet: a rigid body's markers in body coordinates, tolerances, pivot
                  (NAME.toml, docs/marker_sets.md); the wing is one (irtrack.body.bodyframe)
"""
