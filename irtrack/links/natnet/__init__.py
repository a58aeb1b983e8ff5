"""irtrack as a NatNet server (the protocol of OptiTrack Motive), so that NatNet clients and
ROS drivers read irtrack's tracking.

    model      StreamModel (what the model definitions describe) and StreamFrame (one frame
               of data), in irtrack's units (mm); quaternions of F_B
    packets    NatNet 3.1 messages: ids, server info, model definitions, frame of data
    server     NatNetServer: command and data sockets, unicast clients or multicast
    replay     a recorded dataset tracked by irtrack.pipeline.tracker.Tracker (or by
               irtrack.bodies), as StreamFrames at the dataset's frame rate
    bodies     tracked rigid bodies (irtrack.bodies) as NatNet: one rigid body per marker set

Only the server side is written here; clients are the PyPI `natnet` package or Motive's SDK.
"""
