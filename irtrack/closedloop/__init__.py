"""The closed-loop simulator and the paper's experiments: composes the vision pipeline
(irtrack), the controllers (controller) and the simulated hardware (synthetic_data).

    loop             run_loop: plant -> sensor -> 60 Hz link -> controller, every delay explicit
    vision_sensor    the cameras as the loop's sensor (render, detect, reconstruct)
    identification   the FF static map, the backlash width, the open-loop RLS run
    factories        controllers and sensors by name
    scenario         one tracking run and its TOML form
    cases            one run: its figures (W_b, L_b, RMS) and time series
    grid             Tables I-II's grid over a process pool
    tables           the tables beside the paper's
    plots            PNG figures of a grid
    literal          why the literal eq. (23) falls short
    runner           a vision case with its recording and latency figures (irtrack-run)
"""
