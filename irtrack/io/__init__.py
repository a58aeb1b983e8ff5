"""Files in and out: datasets, exports, recordings, and writing outputs safely.

    files            Outputs (a run's outputs all or none), made_once, JSON summaries,
                     SIGTERM as an interrupt (reading and atomic writing: records.file_safety)
    framesource      dataset folders of frames (FrameSource), detection CSV files
    export           writers of tracking results: markers CSV, wing CSV, C3D, JSON summary
    recording        Rerun recordings of the tracker and the closed loop
    recording_style  how a recording looks in the viewer: colours, sizes, framing
    truth            tracking results against a dataset's truth files (truth_error)
    user_cache       where irtrack keeps what it makes for a user (calibrations, runs)
"""
