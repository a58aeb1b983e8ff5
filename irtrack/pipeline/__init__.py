"""The tracker: the stages composed, frame sets in, labeled markers and the wing shape out.

    tracker_inputs  FrameInputs: a frame set (grey frames, object-mode tiles or
                    Detections) checked against the rig, detected per camera
    kernels         track_markers: the tracking-mode measurement in compiled code
    tracker         Tracker: detect -> undistort -> match / correspond -> triangulate ->
                    label (acquire, Kalman) -> F_B and z; TrackerConfig, FrameResult
"""
