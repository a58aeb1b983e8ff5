"""Experiment definitions: what is run, and how one run is set up.

    factories       controllers and sensors by name
    identification  the FF static map, the backlash width, the open-loop RLS run
    scenario        one tracking run and its TOML form
    cases           one run: its figures (W_b, L_b, RMS) and time series
    grid            Tables I-II's grid over a process pool
    fault_campaign  the built-in fault campaign: the nominal case and each fault
    literal         why the literal eq. (23) falls short
    runner          a vision case with its recording and latency figures (irtrack-run)
"""
