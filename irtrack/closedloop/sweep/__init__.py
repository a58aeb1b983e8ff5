"""Campaigns of closed-loop runs on Dask (``irtrack-sweep``): one Parquet row per run.

    campaign      a campaign and its TOML form: axes (faults too), plant draws, controller
                  variants; the runs by index, each with its key and seeds (built-in ones in
                  campaigns/)
    build         a run's plant and sensor from the campaign's parameters
    task          run_task(campaign, index) -> row: one run as a pure task
    fault_rows    a fault axis's rows: the fault campaign's figures, the degradation assembled
    wing_axes     a whole-wing campaign (a shape axis): its seeds, scenarios, what it refuses
    wing_rows     a whole-wing campaign's rows (irtrack-run --whole-wing's runs) and table
    store         the Parquet results file: written as rows complete, read back to resume
    integrity     what a results file proves it holds: row checksums, every row group read
    addresses     the scheduler's and dashboard's addresses checked, the handshake probed
    guards        a sweep's --out alone, signals deferred while its cluster starts or closes
    execute       run_sweep: the runs not yet done as tasks on a LocalCluster or a cluster
    report        tables and plots of a results file, a sample of its rows re-run
    fault_report  the same for a fault axis: each fault over seeds, the goals missed
    multirate     the literal law's derivative readings and host rates side by side
"""
