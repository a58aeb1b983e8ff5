"""Wand (or single-LED) calibration of a camera rig -> an anipose-layout TOML.

Stages, one module each: `sightings` (2-D input: blobs, wand identification,
CSV), `initialise` (essential matrices, camera graph, focal scan), `model` +
`bundle` (parameter layout, sparse Levenberg-Marquardt), `calibrate` (the solve
with outlier rounds), `world` (ground square / wing-box triad), `report`,
`output` (atomic writes with backup), `cli` (`irtrack-calibrate`), `demo`.

    from calibration.calibrate import calibrate, CalibrationOptions
    result = calibrate(sightings, initial_cameras, CalibrationOptions())
"""
