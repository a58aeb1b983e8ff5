"""The closed loop in real time, and hardware in the loop.

    natnet_sensor  the loop's measurements from a NatNet stream (Motive or irtrack-serve)
    loop           run_realtime: a NatNet sensor in, servo lines out, on the wall clock
    hil            the simulated wing as the physical system, in real time
                   (irtrack-serve --plant)
"""
