"""The closed loop in real time, and hardware in the loop.

    natnet_sensor  the loop's measurements from a NatNet stream (Motive or irtrack-serve)
    camera_sensor  the loop's measurements from live cameras (irtrack-run --sensor cameras)
    plant_cameras  camera backend "plant": the hil plant's cameras, driven by the servo link
    loop           run_realtime: a real-time sensor in, servo lines out, on the wall clock
    hil            the simulated wing as the physical system, in real time
                   (irtrack-serve --plant)
"""
