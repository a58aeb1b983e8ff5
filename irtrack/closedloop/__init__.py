"""The closed-loop simulator and the paper's experiments: composes the vision pipeline
(irtrack), the controllers (controller) and the simulated hardware (synthetic_data).

By role, each folder with its own index:

    sim/          the simulated loop and its sensors: run_loop, the cameras as the sensor,
                  faults, the loop's own calibration, the host's timed span
    experiments/  experiment definitions: scenarios, cases, identification, the grid of
                  Tables I-II, the fault campaign, the main job (irtrack-run)
    results/      tables beside the paper's, means with 95 % intervals, plots
    realtime/     real time and hardware in the loop: the NatNet sensor, the wall-clock
                  loop, the simulated wing served as hardware
    sweep/        campaigns of runs on Dask (irtrack-sweep)
    wing/         the whole wing: all six modules, its identification, controllers, table
"""
