"""Live cameras: acquisition backends, the rig file, frame-set sync and camera nodes.

    backend    the one small camera interface (Camera, Grab, CameraSettings) and registry
    pylon      Basler cameras through pypylon (extra irtrack[pylon]), emulator included
    opencv     cv2.VideoCapture: UVC devices and video files
    folder     a dataset camera folder played at a set rate (dry runs)
    fake       simulated cameras for tests: timestamps, jitter, drops, a slow camera
               (backend "plant", the hardware-in-the-loop plant's cameras, lives in
               irtrack.closedloop.realtime.plant_cameras)
    rig_file   cameras.toml: calibration camera name -> device and settings
    sync       frame sets grouped by trigger count or timestamps; drops; host clock map
    groups     the cameras of one trigger grabbed in turn, a round per exposure
    live       the opened rig: grab threads per trigger group (or the reader grabbing),
               bounded queues, frame sets
    shm        grab processes handing frames over in shared memory (acquisition = processes)
    record     a rig recorded to a dataset folder plus its timing CSV
    nodes      2-D detections sent by camera nodes over UDP, and their receiver
    check      irtrack-cameras check: per-camera frames, blobs, drops, thumbnails
    emulate    a rig file of pylon emulated cameras that play a dataset's frames
    coverage   a live wand session's sightings per image region, what needs more
"""
