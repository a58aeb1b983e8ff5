"""irtrack-run's input files and output paths, checked before the run starts.

``check_inputs(args, given)`` (called by run_options.check_options) raises OptionError /
CalibrationError, one line naming the file, the field and the fix, for:
- a scenario TOML with an unknown key, or values of the wrong type or out of range (a
  string for a number, NaN, a run longer than an hour, a negative seed);
- a calibration file (``--calibration`` or the scenario's ``calibration``) for the vision
  sensor that does not describe the simulated rig: other camera names or sizes, or views
  of the wing that do not agree (another rig's calibration, cameras that moved);
- ``--plots`` that is not a writable folder, ``--json`` and ``--rrd`` naming one file.
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import numpy as np

from irtrack.records.errors import CalibrationError, ConfigError
from irtrack.records.file_safety import check_folder, load_toml

MAX_REPROJECTION_PX = 2.0  # a calibration of the rig triangulates its views to < 1 px


def check_scenario_values(doc: dict, path) -> None:
    """The keys and values of a scenario TOML: known keys, types and ranges
    (scenario.check_fields), and a run no longer than MAX_RUN_S."""
    from irtrack.closedloop.experiments.scenario import MAX_RUN_S, Scenario, check_fields

    doc = check_fields(doc, str(path), known={f.name for f in fields(Scenario)})
    if doc.get("duration_s") is None:
        omega = doc.get("omega_rad_s", 3.0)
        total = doc.get("settle_s", 6.0) + max(doc.get("steady_cycles", 4) * 2 * math.pi / omega,
                                               doc.get("steady_min_s", 4.0))
        if total > MAX_RUN_S:
            raise ConfigError(f"{path}: settle_s + steady_cycles periods make a {total:.0f} s"
                              f" run; keep it <= {MAX_RUN_S:g} s (or set duration_s)")


def check_calibration_file(path, what: str = "--calibration") -> None:
    """A calibration file for the vision sensor: it must name the simulated rig's cameras
    with their sizes and triangulate the wing's LEDs, as those cameras see them, to within
    MAX_REPROJECTION_PX (its world frame may differ: F_B is fitted to the wing box)."""
    from irtrack.closedloop.sim.vision_sensor import check_calibration_matches
    from irtrack.records.rig import Rig, RigArrays
    from irtrack.triangulate.triangulation import triangulate
    from synthetic_data.smartx_rig import default_rig
    from synthetic_data.wing import default_layout, marker_positions_world

    rig = Rig.load(path)
    true_rig = default_rig()
    try:
        check_calibration_matches(rig, true_rig)
    except CalibrationError as exc:
        raise CalibrationError(f"{what} {path}: {exc}") from None
    layout = default_layout()
    pixels = true_rig.project(marker_positions_world(layout, np.zeros(layout.n_stations)))
    arrays = RigArrays.from_rig(rig)
    try:
        views = triangulate(arrays, arrays.undistort(pixels), max_view_error_px=np.inf
                            ).view_error_px
    except np.linalg.LinAlgError:  # degenerate: e.g. every camera at one place
        views = np.full(1, np.nan)
    error = float(np.nanmedian(views)) if np.isfinite(views).any() else math.inf
    if not error <= MAX_REPROJECTION_PX:
        raise CalibrationError(
            f"{what} {path} does not describe the simulated rig: the wing's LEDs as its"
            f" cameras see them triangulate to {error:.3g} px of reprojection error (a"
            f" calibration of the rig: < 1 px); it is another rig's, or its cameras moved:"
            " drop --calibration (irtrack's own) or calibrate this rig")


def _check_dark_time(args) -> None:
    """--dark-camera NAME@T with T inside the run (after its end the option does nothing)."""
    from irtrack.closedloop.experiments.scenario import Scenario

    name, _, text = args.dark_camera.partition("@")
    try:
        at = float(text)
    except ValueError:
        return  # run_options.parse_dark_camera says what is wrong with it
    total = Scenario(omega_rad_s=args.omega or 3.0, duration_s=args.duration_s).total_s
    if math.isfinite(at) and at >= total:
        raise ConfigError(f"--dark-camera {args.dark_camera}: the run ends at {total:g} s, so"
                          f" {name} would never go dark; give a time before {total:g} s")


def check_inputs(args, given: set[str]) -> None:
    """The files irtrack-run reads and the paths it writes (see the module docstring)."""
    sensor = args.sensor
    calibration = str(args.calibration) if args.calibration is not None else ""
    if getattr(args, "scenario", None):
        doc = load_toml(args.scenario, "scenario file", ConfigError, fix="pass an existing"
                        " TOML")
        check_scenario_values(doc, args.scenario)
        if "sensor" not in given:
            sensor = doc.get("sensor", "model")
        if "calibration" not in given and doc.get("calibration"):
            calibration = doc["calibration"]
    if sensor == "vision" and calibration not in ("", "true"):
        check_calibration_file(calibration, "--calibration" if "calibration" in given
                               else f"scenario {args.scenario}: calibration")
    if getattr(args, "dark_camera", None) and not getattr(args, "scenario", None):
        _check_dark_time(args)
    if getattr(args, "plots", None):
        check_folder(args.plots, "--plots")
    json, rrd = getattr(args, "json", None), getattr(args, "rrd", None)
    if json and rrd and Path(json).absolute() == Path(rrd).absolute():
        raise ConfigError(f"--json and --rrd are the same file {json}; give each output its own"
                     " path")
