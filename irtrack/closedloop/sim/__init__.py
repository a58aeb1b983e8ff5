"""The simulated closed loop and its sensors.

    loop              run_loop: plant -> sensor -> 60 Hz link -> controller, every delay
                      explicit; the measurement model sensor (ModelSensor)
    vision_sensor     the cameras as the loop's sensor (render, detect, reconstruct)
    span_priority     real-time scheduling of the span a host times (SpanPriority)
    faults            faults of a run (NAME[:PARAM]@START[+DURATION]), each where it happens
    fault_frames      camera faults on rendered frames: bumped, dark, stray reflections
    self_calibration  the loop's own calibration of the rig, made as a user makes one
"""
