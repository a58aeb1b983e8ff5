"""The tracker: the stages composed, frame sets in, labeled markers and the wing shape out.

    tracker_inputs  FrameInputs: a frame set (grey frames, object-mode tiles or
                    Detections) checked against the rig, detected per camera
    masks           static masks: the bright spots a rig sees without the markers, left
                    out of the observations
    view_consistency  the n-view solve's verdict on each observation (blob flags) and the
                    per-camera thresholds of its view-consistency test
    kernels         track_markers: the tracking-mode measurement in compiled code
    tracker         Tracker: detect -> undistort -> match / correspond -> triangulate ->
                    label (acquire, Kalman) -> F_B and z; TrackerConfig
    frame_result    FrameResult: one frame set's markers, flags, position covariances, shape
"""
