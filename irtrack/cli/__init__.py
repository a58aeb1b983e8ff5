"""The console scripts of irtrack (calibration/cli.py and synthetic_data/cli.py are the other
two), which compose everything.

    plumbing     what every console script shares: one-line usage errors and warnings,
                 SIGTERM as Ctrl-C, the exit statuses, the line naming a missing extra
    track        irtrack-track: frames of calibrated cameras -> labeled markers, wing shape
    serve        irtrack-serve: the tracking as a NatNet server (optionally the wing in the loop)
    run          irtrack-run: the morphing wing in closed loop, one run, seeds or the tables
    run_options  irtrack-run's options: which apply to which mode, values checked
    run_inputs   irtrack-run's input files and output paths, checked before the run
    run_natnet   irtrack-run --sensor natnet: the loop on a NatNet stream in real time
    run_report   what irtrack-run prints and writes: summary tables, JSON documents
    run_wing     irtrack-run --whole-wing: the whole wing's runs and table
    sweep        irtrack-sweep: campaigns of closed-loop runs on Dask
    cameras      irtrack-cameras: live cameras checked, recorded, or run as camera nodes
    bodies       irtrack-bodies: rigid-body marker sets created from a static capture, checked
    track_bodies irtrack-track --bodies: rigid bodies tracked, poses CSV / C3D / JSON / Rerun
"""
