"""The paper's experiments in simulation (Sun et al. 2022, Section IV; SPEC.md section 4).

- tracking: module 2 (stations 3, 4; 0-based 2, 3) follows A sin(omega t), A = 4 mm,
  omega in {3, 6, 9, 12} rad/s, with or without the disturbance of modules 1 and 3;
- the grid of Tables I-II for every controller (``run_grid``);
- the open-loop identification run (20 deg, frequency sweep 0.2 pi .. 4 pi rad/s, RLS on at
  1.5 s) with its prediction error (``run_identification``).

Controllers by name (``CONTROLLERS``): ff, imndi (recommended: receding-horizon IM-NDI),
imndi-paper (literal eq. 23 with the paper's safeguards), indi, pid. Sensors by name
(``SENSORS``): model (measurement model) and vision (irtrack.closed_loop: the cameras).
Metrics are computed on the camera frames (measurement vs the reference at the exposure
midpoint) over the steady window, per channel, then averaged over the two channels.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from controller import (
    BacklashInverse,
    FeedForward,
    HorizonConfig,
    HorizonImndiController,
    ImndiConfig,
    ImndiController,
    IncrementalModel,
    IndiController,
    InputLimits,
    PidController,
    backlash_metrics,
    estimate_backlash_width,
    improvement_percent,
    rms_error,
)
from irtrack.errors import ConfigError
from irtrack.loop import Disturbance, LoopConfig, LoopResult, ModelSensor, Sensor, run_loop
from synthetic_data.plant import MorphingPlant, PlantParams, hysteresis_sweep, static_sweep

OMEGAS_RAD_S = (3.0, 6.0, 9.0, 12.0)
AMPLITUDE_MM = 4.0
CONTROLLED = (2, 3)
NEIGHBOURS = (1, 4)  # the adjacent stations of modules 1 and 3 (0-based)

# Sun et al. 2022, Tables I and II (SPEC.md section 4); W_b, L_b in mm, RMS in the paper's unit.
PAPER_TABLE_I = {
    "W_b": {"ff": (2.5050, 3.3850, 4.5000, 5.6000), "imndi": (0.6250, 1.3550, 1.9750, 2.0750)},
    "L_b": {"ff": (10.0409, 10.1399, 10.1823, 10.1116),
            "imndi": (11.0592, 11.0309, 10.9743, 10.8187)},
}
PAPER_TABLE_II = {  # (omega, disturbed) -> (FF, IM-NDI, improvement %)
    (3.0, False): (1.17, 0.34, 71.06), (3.0, True): (1.76, 0.62, 64.78),
    (6.0, False): (1.55, 0.55, 64.40), (6.0, True): (2.19, 0.74, 66.34),
    (9.0, False): (1.95, 0.73, 62.61), (9.0, True): (2.43, 0.86, 64.69),
    (12.0, False): (2.37, 0.84, 64.69), (12.0, True): (2.98, 0.87, 70.82),
}

CONTROLLER_LABELS = {
    "ff": "FF (static 2x2 map from a static sweep)",
    "imndi": "IM-NDI recommended: receding horizon H=8 on the online incremental model "
    "(N=10, gamma=0.9995, 3 s FF warm-up), neighbour stations as outputs, backlash inverse "
    "(width from the static sweep, switched on the planned reversal > 0.4 deg, overdrive jump)",
    "imndi-paper": "IM-NDI paper (literal eq. 23, N=50, paper's safeguards)",
    "indi": "INDI (one-step, fixed effectiveness)",
    "pid": "PID (static decoupler, anti-windup)",
}


@dataclass(frozen=True)
class Scenario:
    """One tracking run. Times in s; the steady window is [settle_s, end)."""

    controller: str = "imndi"
    omega_rad_s: float = 3.0
    disturbed: bool = False
    amplitude_mm: float = AMPLITUDE_MM
    settle_s: float = 6.0
    steady_cycles: int = 4
    steady_min_s: float = 4.0
    duration_s: float | None = None  # default: settle_s + max(steady_cycles T, steady_min_s)
    disturbance_on_s: float = 4.0
    disturbance_off_s: float = math.inf
    sensor: str = "model"
    seed: int = 0
    # vision sensor only (irtrack.closed_loop): rendering, calibration file ("" = true rig),
    # host latency modelled as 5-7 ms instead of measured, a camera going dark at a time
    render: str = "object"
    frames: str = "auto"  # frames the host measures: every | newest | auto (vision: newest)
    calibration: str = ""
    latency_model: bool = False
    dark_camera: str = ""
    dark_at_s: float = 0.0

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                f"unknown controller '{self.controller}'; expected one of {sorted(CONTROLLERS)}"
            )
        if self.sensor not in SENSORS:
            raise ConfigError(f"unknown sensor '{self.sensor}'; expected one of {sorted(SENSORS)}")
        if not self.omega_rad_s > 0:
            raise ConfigError(f"omega_rad_s must be > 0, found {self.omega_rad_s}")
        if not self.amplitude_mm > 0:
            raise ConfigError(f"amplitude_mm must be > 0, found {self.amplitude_mm}")
        cycle_s = 2 * math.pi / self.omega_rad_s
        if self.duration_s is not None and self.duration_s < self.settle_s + cycle_s:
            raise ConfigError(
                f"duration_s {self.duration_s:g} must cover settle_s {self.settle_s:g} plus one "
                f"reference cycle ({cycle_s:.2f} s at omega {self.omega_rad_s:g} rad/s), where "
                f"W_b and L_b are measured; use --duration-s "
                f"{math.ceil(self.settle_s + cycle_s):d} or more"
            )

    @classmethod
    def from_toml(cls, path, **overrides) -> Scenario:
        """Read a scenario TOML (keys = the field names); an unknown key raises ConfigError
        naming it."""
        import tomllib
        from dataclasses import fields
        from pathlib import Path

        try:
            with Path(path).open("rb") as f:
                doc = tomllib.load(f)
        except FileNotFoundError as exc:
            raise ConfigError(f"scenario file {path} not found; pass an existing TOML") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"scenario file {path} is not valid TOML: {exc}") from exc
        names = {f.name for f in fields(cls)}
        for key in doc:
            if key not in names:
                raise ConfigError(
                    f"{path}: unknown scenario key '{key}'; expected one of {sorted(names)}"
                )
        doc.update(overrides)
        return cls(**doc)

    @property
    def total_s(self) -> float:
        if self.duration_s is not None:
            return float(self.duration_s)
        period = 2 * math.pi / self.omega_rad_s
        return self.settle_s + max(self.steady_cycles * period, self.steady_min_s)


# -- the FF map, identified once per plant from a static sweep --------------------------------
@functools.lru_cache(maxsize=8)
def identified_static_map(params: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """K (2, 2) mm/deg and c (2,) mm of module 2 from the plant's static sweep."""
    from controller import fit_static_map

    u, z = static_sweep(params, CONTROLLED)
    return fit_static_map(u, z)


# -- controllers by name ------------------------------------------------------------------------
def make_ff(params: PlantParams, seed: int) -> FeedForward:
    k, c = identified_static_map(params)
    return FeedForward(k, c)


@functools.lru_cache(maxsize=8)
def identified_backlash_deg(params: PlantParams) -> np.ndarray:
    """Play width (2,) deg of module 2's servos from the up/down staircase of the plant."""
    k, _ = identified_static_map(params)
    return estimate_backlash_width(*hysteresis_sweep(params, CONTROLLED), k)


def make_imndi(
    params: PlantParams, seed: int, backlash_inverse: bool = True, backlash_scale: float = 1.0,
    backlash_threshold_deg: float = 0.4, backlash_lead_steps: int = 3,
    backlash_source: str = "plan", backlash_shaper: tuple = ((2.0, 0), (-1.0, 1)),
    neighbours: bool = True, **overrides,
):
    """Recommended IM-NDI. The backlash inverse flips when the next 3 planned increments reverse
    the command by > 0.4 deg (late enough that the output reaches the reference's extreme) with
    an overdrive pulse (2x the jump for one sample, then 1x) that crosses the play fast, so the
    output dwells briefly at the tip instead of turning back early (Table I's L_b)."""
    ff = make_ff(params, seed)
    cfg = replace(HorizonConfig(seed=seed), **overrides)
    ctrl = HorizonImndiController(
        2, 2, cfg, limits=_limits(params), warmup_policy=lambda y, r, prev: ff.command(r),
        extra_outputs=len(NEIGHBOURS) if neighbours else 0,
    )
    if backlash_inverse:
        return BacklashInverse(
            ctrl, backlash_scale * identified_backlash_deg(params), backlash_threshold_deg,
            backlash_lead_steps, backlash_source, backlash_shaper,
        )
    return ctrl


def make_imndi_paper(params: PlantParams, seed: int, **overrides) -> ImndiController:
    cfg = replace(ImndiConfig(seed=seed), **overrides)
    return ImndiController(2, 2, cfg, limits=_limits(params))


def make_indi(params: PlantParams, seed: int, factor: float = 0.3) -> IndiController:
    k, _ = identified_static_map(params)
    return IndiController(factor * k, limits=_limits(params))


def make_pid(params: PlantParams, seed: int) -> PidController:
    k, _ = identified_static_map(params)
    return PidController(np.linalg.inv(k), kp=1.0, ki=8.0, kd=0.0, limits=_limits(params))


def _limits(params: PlantParams) -> InputLimits:
    return InputLimits(-params.servo_limit_deg, params.servo_limit_deg,
                       params.servo_rate_limit_deg_s / 60.0)


CONTROLLERS: dict[str, Callable] = {
    "ff": make_ff,
    "imndi": make_imndi,
    "imndi-paper": make_imndi_paper,
    "indi": make_indi,
    "pid": make_pid,
}

SensorFactory = Callable[[Scenario, PlantParams], Sensor]
def _vision_sensor(scenario: Scenario, params: PlantParams) -> Sensor:
    from irtrack.closed_loop import vision_sensor

    return vision_sensor(scenario)


SENSORS: dict[str, SensorFactory] = {
    "model": lambda scenario, params: ModelSensor(seed=scenario.seed + 7919),
    "vision": _vision_sensor,
}


def register_sensor(name: str, factory: SensorFactory) -> None:
    """Make a sensor available to scenarios and ``irtrack-run --sensor name``."""
    SENSORS[name] = factory


# -- one run ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CaseFigures:
    """Figures of one run (mm): mean over the two channels; per channel in *_per_channel."""

    controller: str
    omega: float
    disturbed: bool
    W_b_mm: float
    L_b_mm: float
    rms_mm: float
    W_b_per_channel_mm: tuple[float, float]
    L_b_per_channel_mm: tuple[float, float]
    rms_per_channel_mm: tuple[float, float]
    mean_age_s: float
    max_age_s: float
    mean_processing_s: float
    held_samples: int
    seed: int

    def as_dict(self) -> dict:
        return asdict(self)


def reference_fn(scenario: Scenario) -> Callable[[np.ndarray], np.ndarray]:
    a, w = scenario.amplitude_mm, scenario.omega_rad_s

    def reference(t_s):
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.repeat((a * np.sin(w * t))[:, None], 2, axis=1)

    return reference


def run_case(
    scenario: Scenario, params: PlantParams | None = None, controller_overrides: dict | None = None,
    sensor: Sensor | None = None,
) -> tuple[CaseFigures, LoopResult]:
    """Run one tracking scenario; return its figures and the full time series.

    sensor: a ready sensor (e.g. a VisionSensor with a recorder); default: built from
    ``scenario.sensor``.
    """
    params = params or PlantParams.from_toml()
    make = CONTROLLERS[scenario.controller]
    ctrl = make(params, scenario.seed, **(controller_overrides or {}))
    sensor = sensor or SENSORS[scenario.sensor](scenario, params)
    disturbance = (Disturbance(t_on_s=scenario.disturbance_on_s,
                               t_off_s=scenario.disturbance_off_s)
                   if scenario.disturbed else None)
    extra = NEIGHBOURS if getattr(ctrl, "n_extra", 0) else ()
    cfg = LoopConfig(
        duration_s=scenario.total_s, seed=scenario.seed, controlled_stations=CONTROLLED,
        extra_stations=extra, exposure_s=getattr(sensor, "exposure_s", LoopConfig.exposure_s),
        frames=scenario.frames if scenario.frames != "auto"
        else ("newest" if scenario.sensor == "vision" else "every"),
    )
    result = run_loop(MorphingPlant(params), sensor, ctrl, reference_fn(scenario), cfg, disturbance)
    return figures(scenario, result, getattr(ctrl, "n_held", 0)), result


def figures(scenario: Scenario, result: LoopResult, held: int = 0) -> CaseFigures:
    """W_b, L_b and RMS over the steady window, from the camera frames."""
    sel = (result.frame_t_mid_s >= scenario.settle_s) & np.all(
        np.isfinite(result.frame_z_measured_mm[:, list(CONTROLLED)]), axis=1
    )
    t = result.frame_t_mid_s[sel]
    meas = result.frame_z_measured_mm[sel][:, list(CONTROLLED)]
    ref = result.frame_z_ref_mm[sel]
    w, lb, rms = [], [], []
    for c in range(2):
        m = backlash_metrics(ref[:, c], meas[:, c], scenario.omega_rad_s * t, scenario.amplitude_mm)
        w.append(m.W_b_mm)
        lb.append(m.L_b_mm)
        rms.append(rms_error(ref[:, c], meas[:, c]))
    steady = result.t_s >= scenario.settle_s
    return CaseFigures(
        controller=scenario.controller, omega=scenario.omega_rad_s, disturbed=scenario.disturbed,
        W_b_mm=float(np.mean(w)), L_b_mm=float(np.mean(lb)), rms_mm=float(np.mean(rms)),
        W_b_per_channel_mm=tuple(w), L_b_per_channel_mm=tuple(lb), rms_per_channel_mm=tuple(rms),
        mean_age_s=float(np.nanmean(result.age_s[steady & result.fresh])),
        max_age_s=float(np.nanmax(result.age_s[steady & result.fresh])),
        mean_processing_s=float(np.nanmean(result.frame_processing_s)),
        held_samples=int(held), seed=scenario.seed,
    )


# -- the grid ------------------------------------------------------------------------------------
GRID_CONTROLLERS = ("ff", "imndi", "imndi-paper", "indi", "pid")


def grid_scenarios(
    controllers=GRID_CONTROLLERS, omegas=OMEGAS_RAD_S, sensor: str = "model", seed: int = 0,
) -> list[Scenario]:
    """Every controller x omega x disturbed cell; seeds differ per cell, fixed by ``seed``."""
    out = []
    for c in controllers:
        for wi, w in enumerate(omegas):
            for d in (False, True):
                cell_seed = seed * 1000 + wi * 10 + int(d)  # same noise for every controller
                out.append(Scenario(controller=c, omega_rad_s=float(w), disturbed=d,
                                    sensor=sensor, seed=cell_seed))
    return out


def steady_trace(scenario: Scenario, result: LoopResult) -> dict:
    """Steady-window camera frames of the controlled stations, for plots: t_s (F,),
    ref_mm (F, 2), meas_mm (F, 2)."""
    sel = (result.frame_t_mid_s >= scenario.settle_s) & np.all(
        np.isfinite(result.frame_z_measured_mm[:, list(CONTROLLED)]), axis=1
    )
    return {
        "t_s": result.frame_t_mid_s[sel],
        "ref_mm": result.frame_z_ref_mm[sel],
        "meas_mm": result.frame_z_measured_mm[sel][:, list(CONTROLLED)],
    }


def _run_figures(args) -> dict:
    scenario, params, with_trace = args
    fig, result = run_case(scenario, params)
    out = fig.as_dict()
    if with_trace:
        out["_trace"] = steady_trace(scenario, result)
    return out


def run_grid(
    scenarios: list[Scenario], params: PlantParams | None = None, processes: int | None = None,
    progress: bool = True, with_trace: bool = False,
) -> list[dict]:
    """Run scenarios (in parallel over processes; each deterministic from its seed).

    Returns one CaseFigures dict per scenario, in order; with_trace adds "_trace" (see
    steady_trace) for plots."""
    import multiprocessing as mp

    from tqdm import tqdm

    params = params or PlantParams.from_toml()
    identified_static_map(params)  # identify once before forking
    identified_backlash_deg(params)
    jobs = [(s, params, with_trace) for s in scenarios]
    n = processes if processes is not None else min(len(jobs), mp.cpu_count() or 1)
    bar = tqdm(total=len(jobs), desc="grid", unit="run", disable=not progress)
    out = []
    if n <= 1:
        for j in jobs:
            out.append(_run_figures(j))
            bar.update()
    else:
        with mp.get_context("fork").Pool(n) as pool:
            for r in pool.imap(_run_figures, jobs):
                out.append(r)
                bar.update()
    bar.close()
    return out


def table_rows(grid: list[dict]) -> dict:
    """Index the grid: (controller, omega, disturbed) -> row."""
    return {(r["controller"], float(r["omega"]), bool(r["disturbed"])): r for r in grid}


def format_tables(grid: list[dict], controllers=GRID_CONTROLLERS) -> str:
    """Table I (W_b, L_b, undisturbed) and Table II (RMS, improvement vs FF) with the paper's
    values beside ours."""
    idx = table_rows(grid)
    lines = ["Controllers:"] + [f"  {c:12s} {CONTROLLER_LABELS[c]}" for c in controllers]
    head = "omega [rad/s]".ljust(26) + "".join(f"{w:>10g}" for w in OMEGAS_RAD_S)
    lines += ["", "Table I: backlash metrics, mm (undisturbed; mean of channels 3 and 4)", head]
    for metric in ("W_b", "L_b"):
        for c in controllers:
            vals = [idx.get((c, w, False), {}).get(f"{metric}_mm", np.nan) for w in OMEGAS_RAD_S]
            lines.append(f"{metric} {c} (ours)".ljust(26) + "".join(f"{v:10.3f}" for v in vals))
        for c in ("ff", "imndi"):
            lines.append(f"{metric} {c} (paper)".ljust(26)
                         + "".join(f"{v:10.3f}" for v in PAPER_TABLE_I[metric][c]))
        lines.append(f"{metric} ideal".ljust(26) + "".join(
            f"{(0.0 if metric == 'W_b' else 2 * math.sqrt(2) * AMPLITUDE_MM):10.3f}"
            for _ in OMEGAS_RAD_S))
    cells = [(w, d) for w in OMEGAS_RAD_S for d in (False, True)]
    lines += ["", "Table II: RMS tracking error (ours mm; paper in its unit) and improvement vs FF",
              "omega/disturbed".ljust(26) + "".join(f"{f'{w:g}/' + ('y' if d else 'n'):>9s}"
                                                   for w, d in cells)]
    for c in controllers:
        vals = [idx.get((c, w, d), {}).get("rms_mm", np.nan) for w, d in cells]
        lines.append(f"RMS {c} (ours)".ljust(26) + "".join(f"{v:9.3f}" for v in vals))
    for c in controllers:
        if c == "ff":
            continue
        vals = []
        for w, d in cells:
            ff, other = idx.get(("ff", w, d)), idx.get((c, w, d))
            vals.append(improvement_percent(ff["rms_mm"], other["rms_mm"]) if ff and other
                        else np.nan)
        lines.append(f"improv. {c} % (ours)".ljust(26) + "".join(f"{v:9.1f}" for v in vals))
    lines.append("RMS FF (paper)".ljust(26) + "".join(
        f"{PAPER_TABLE_II[cell][0]:9.2f}" for cell in cells))
    lines.append("RMS IM-NDI (paper)".ljust(26) + "".join(
        f"{PAPER_TABLE_II[cell][1]:9.2f}" for cell in cells))
    lines.append("improv. % (paper)".ljust(26) + "".join(
        f"{PAPER_TABLE_II[cell][2]:9.1f}" for cell in cells))
    return "\n".join(lines)


# -- open-loop identification ---------------------------------------------------------------------
@dataclass
class IdentificationResult:
    """Open-loop identification run: per 60 Hz sample (K,): t_s, u_deg (K, 2), y_mm (K, 2),
    prediction error eps_mm (K, 2) (NaN before identification starts)."""

    t_s: np.ndarray
    u_deg: np.ndarray
    y_mm: np.ndarray
    eps_mm: np.ndarray
    identify_on_s: float

    def rms_error_mm(self, t0_s: float, t1_s: float) -> float:
        sel = (self.t_s >= t0_s) & (self.t_s < t1_s)
        return rms_error(np.zeros_like(self.eps_mm[sel]), self.eps_mm[sel])


def run_identification(
    params: PlantParams | None = None, duration_s: float = 20.0, amplitude_deg: float = 20.0,
    omega_start: float = 0.2 * math.pi, omega_end: float = 4.0 * math.pi,
    identify_on_s: float = 1.5, window: int = 50, forgetting: float = 0.99995,
    cov0: float = 1e3, seed: int = 0,
) -> IdentificationResult:
    """Sinusoidal servo input of amplitude_deg on both servos of module 2 (the second in
    quadrature), angular frequency swept linearly from omega_start to omega_end; RLS of the
    extended incremental model (paper's N, gamma, Cov0) switched on at identify_on_s."""
    params = params or PlantParams.from_toml()
    plant = MorphingPlant(params)
    sensor = ModelSensor(seed=seed)
    model = IncrementalModel(2, 2, window, forgetting, cov0)
    w_rate = (omega_end - omega_start) / duration_s

    def servo(t):
        phase = omega_start * t + 0.5 * w_rate * t * t
        return amplitude_deg * np.array([np.sin(phase), np.cos(phase) - 1.0])

    class _OpenLoop:
        preview_steps = 0
        held = False

        def __init__(self):
            self.n = 0
            self.last_eps = np.full(2, np.nan)

        def step(self, y, y_ref, preview=None):
            t = self.n / 60.0
            self.n += 1
            self.last_eps = model.observe(y, identify=t >= identify_on_s)
            u = servo(t)
            model.commit_input(u)
            return u

    ctrl = _OpenLoop()
    res = run_loop(plant, sensor, ctrl, lambda t: np.zeros((np.size(t), 2)),
                   LoopConfig(duration_s=duration_s, seed=seed))
    return IdentificationResult(res.t_s, res.u_deg[:, list(CONTROLLED)], res.z_measured_mm,
                                res.rls_error_mm, identify_on_s)


# -- figures --------------------------------------------------------------------------------------
def plot_loops(grid: list[dict], out_dir, controllers=GRID_CONTROLLERS) -> list:
    """One PNG per controller: measurement vs reference (channel 3) per omega, undisturbed,
    with the ideal segment and where W_b and L_b are measured (like Sun et al. Figs. 6c, 7c)."""
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt

    from controller import loop_geometry, steady_cycle

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    idx = table_rows(grid)
    written = []
    a = AMPLITUDE_MM
    for c in controllers:
        rows = [idx.get((c, w, False)) for w in OMEGAS_RAD_S]
        if not any(r and "_trace" in r for r in rows):
            continue
        fig, axes = plt.subplots(1, len(OMEGAS_RAD_S), figsize=(4.2 * len(OMEGAS_RAD_S), 4.4))
        for ax, w, row in zip(np.atleast_1d(axes), OMEGAS_RAD_S, rows, strict=True):
            if not row or "_trace" not in row:
                ax.set_visible(False)
                continue
            tr = row["_trace"]
            ax.plot(tr["ref_mm"][:, 0], tr["meas_mm"][:, 0], ".", ms=1.5, color="0.6",
                    label="measured frames")
            theta, x, y = steady_cycle(tr["ref_mm"][:, 0], tr["meas_mm"][:, 0], w * tr["t_s"])
            ax.plot(np.append(x, x[0]), np.append(y, y[0]), "-", color="C0", lw=1.5,
                    label="steady cycle")
            ax.plot([-a, a], [-a, a], "k--", lw=1, label="ideal")
            g = loop_geometry(x, y, theta, a)
            ax.plot([g["x_fall_mm"], g["x_rise_mm"]], [0, 0], "-", color="C3", lw=3,
                    label=f"W_b = {row['W_b_per_channel_mm'][0]:.2f} mm")
            lo, hi = g["s_lo_mm"] / np.sqrt(2), g["s_hi_mm"] / np.sqrt(2)
            ax.plot([lo, hi], [lo, hi], "-", color="C2", lw=3, alpha=0.6,
                    label=f"L_b = {row['L_b_per_channel_mm'][0]:.2f} mm")
            ax.set_title(f"omega = {w:g} rad/s")
            ax.set_xlabel("reference z3 [mm]")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
        np.atleast_1d(axes)[0].set_ylabel("measured z3 [mm]")
        fig.suptitle(f"{c}: measurement against reference, undisturbed (channel 3)\n"
                     f"{CONTROLLER_LABELS[c]}", fontsize=9)
        fig.tight_layout()
        path = out_dir / f"loops_{c}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_error_distributions(grid: list[dict], out_dir, controllers=("ff", "imndi")) -> list:
    """Tracking-error histograms per omega, with and without disturbance (like Sun et al.
    Fig. 13), for the given controllers."""
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    idx = table_rows(grid)
    fig, axes = plt.subplots(2, len(OMEGAS_RAD_S), figsize=(4.2 * len(OMEGAS_RAD_S), 7),
                             sharex=True)
    bins = np.linspace(-4.5, 4.5, 181)
    drew = False
    for j, w in enumerate(OMEGAS_RAD_S):
        for i, d in enumerate((False, True)):
            ax = axes[i, j]
            for k, c in enumerate(controllers):
                row = idx.get((c, w, d))
                if not row or "_trace" not in row:
                    continue
                err = (row["_trace"]["meas_mm"] - row["_trace"]["ref_mm"]).ravel()
                ax.hist(err, bins=bins, density=True, histtype="stepfilled", alpha=0.45,
                        color=f"C{k}", label=f"{c}: RMS {row['rms_mm']:.2f} mm")
                drew = True
            ax.set_title(f"omega = {w:g} rad/s, {'disturbed' if d else 'undisturbed'}")
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("tracking error, measured - reference [mm]")
    if not drew:
        plt.close(fig)
        return []
    fig.suptitle("Tracking-error distributions (channels 3 and 4, steady window)")
    fig.tight_layout()
    path = out_dir / "error_distributions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


# -- why the literal law falls short --------------------------------------------------------------
def analyse_literal(
    omega_rad_s: float = 3.0, bounds_mm_per_deg=(0.005, 0.02, 0.05), seed: int = 0,
    params: PlantParams | None = None,
) -> list[dict]:
    """Run the literal eq. (23) (imndi-paper) with several lower bounds on |G11| and measure
    what the identified model and the loop do over the steady window: the identified one-step
    effectiveness |diag G11| (median, mm/deg) against the static gain, the share of samples
    where the bound is active, the share of sign alternations of du (a period-2 limit cycle at
    the Nyquist rate gives ~1), the share of saturated commands, RMS and W_b/L_b. The
    recommended law's G11 and its one-step vs H-step effectiveness are given for comparison."""
    params = params or PlantParams.from_toml()
    k_static, _ = identified_static_map(params)
    rows = []
    for bound in bounds_mm_per_deg:
        scenario = Scenario(controller="imndi-paper", omega_rad_s=omega_rad_s, seed=seed)
        ctrl = make_imndi_paper(params, seed, g11_min_mm_per_deg=bound)
        g11_log = []
        step = ctrl.step

        def logged_step(y, y_ref, preview=None, _step=step, _ctrl=ctrl, _log=g11_log):
            u = _step(y, y_ref, preview)
            _log.append(np.diag(_ctrl.last_g11).copy())
            return u

        ctrl.step = logged_step
        result = _run_with(scenario, params, ctrl)
        fig = figures(scenario, result)
        steady = result.t_s[result.fresh] >= scenario.settle_s
        g11 = np.abs(np.array(g11_log))[steady]
        u = result.u_deg[result.fresh][steady][:, list(CONTROLLED)]
        du = np.diff(u, axis=0)
        alternation = float(np.mean(np.signbit(du[1:]) != np.signbit(du[:-1])))
        rows.append({
            "g11_min_mm_per_deg": bound,
            "median_abs_g11_mm_per_deg": float(np.median(g11)),
            "static_gain_mm_per_deg": float(np.mean(np.diag(k_static))),
            "bound_active_share": float(np.mean(g11 < bound)),
            "du_sign_alternation_share": alternation,
            "saturated_share": float(np.mean(np.abs(u) >= params.servo_limit_deg - 1e-6)),
            "rms_mm": fig.rms_mm, "W_b_mm": fig.W_b_mm, "L_b_mm": fig.L_b_mm,
        })
    # the recommended law on the same case: its model's one-step G11
    scenario = Scenario(controller="imndi", omega_rad_s=omega_rad_s, seed=seed)
    ctrl = make_imndi(params, seed)
    result = _run_with(scenario, params, ctrl)
    fig = figures(scenario, result)
    inner = ctrl.inner if hasattr(ctrl, "inner") else ctrl
    _, s = inner.predict_responses(np.zeros(inner.model.p))
    h, m = inner.config.horizon, inner.m
    # a unit increment du[t] is a 1 deg step held from t on: its effect on y[t+1..t+H]
    step_gain = np.array([s[k * inner.p, 0] for k in range(h)])
    rows.append({
        "controller": "imndi",
        "median_abs_g11_mm_per_deg": float(np.mean(np.abs(np.diag(inner.model.G[:2, :m])))),
        "static_gain_mm_per_deg": float(np.mean(np.diag(k_static))),
        "step_gain_by_horizon_mm_per_deg": step_gain.tolist(),
        "rms_mm": fig.rms_mm, "W_b_mm": fig.W_b_mm, "L_b_mm": fig.L_b_mm,
    })
    return rows


def _run_with(scenario: Scenario, params: PlantParams, ctrl) -> LoopResult:
    sensor = SENSORS[scenario.sensor](scenario, params)
    extra = NEIGHBOURS if getattr(ctrl, "n_extra", 0) else ()
    cfg = LoopConfig(duration_s=scenario.total_s, seed=scenario.seed,
                     controlled_stations=CONTROLLED, extra_stations=extra)
    disturbance = Disturbance(t_on_s=scenario.disturbance_on_s) if scenario.disturbed else None
    return run_loop(MorphingPlant(params), sensor, ctrl, reference_fn(scenario), cfg, disturbance)
