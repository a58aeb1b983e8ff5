"""Closed-loop simulator: plant -> cameras -> processing -> 60 Hz link -> controller -> plant.

``run_loop`` takes a plant (servo commands (12,) deg -> z (12,) mm on a fine step), a Sensor
(ModelSensor here, vision_sensor.VisionSensor for the cameras), a controller and a reference
(t s -> mm); it gives a LoopResult: time series per link tick, per camera frame and per fine
plant step.

Time line (every delay explicit and recorded):
- the plant integrates at its fine step h (>= 1 kHz; default 1/1500 s);
- camera frame f is exposed over [f / fps, f / fps + exposure_s]; its measurement time is the
  exposure midpoint t_mid = f / fps + exposure_s / 2; the sensor sees z_true(t_mid);
- the measurement is available at t_mid + processing_s (the sensor reports processing_s: a
  model value, or the measured host time of the vision pipeline);
- which frames the host measures (LoopConfig.frames): "every" frame, or only the "newest"
  frame that can be ready at each link tick (a latest-frame-wins host: the frames the link
  could not carry are never processed: at 250 FPS and 60 Hz about one frame in four is
  measured; unmeasured frames are NaN in the per-frame arrays);
- the link ticks at link_rate_hz: at tick t_k the newest available frame not yet sent is sent
  (zero-order hold otherwise; a packet can be lost with probability packet_loss); its age at
  control time is t_k - t_mid;
- the controller runs on each fresh sample; its command reaches the servos at
  t_k + command_delay_s and is held (ZOH) until the next one; a tick without a fresh sample
  after the first one (a packet lost, the host late) steps the controller on a missing
  measurement (NaN: it holds, and its identifier knows a sample is missing);
- faults (faults.FaultSchedule, carried by the sensor as ``sensor.faults``): the sensor applies
  the camera and host ones; the loop drops the packets of ``link-loss`` and ``link-burst`` and
  gives the controller NaN during ``measurement-nan``;
- modules 1 and 3 can be driven open loop as the disturbance (Sun et al. 2022, Section IV).

Arrays: stations (12,) in mm (z, positive up in F_B) and deg (servo commands); the controlled
channels are c stations (default CONTROLLED = (2, 3): module 2, channels 3 and 4; the whole
wing: all 12), each driven by the servo of its own index; a
controller may also receive extra measured stations (``extra_stations``, e.g. NEIGHBOURS, the
adjacent stations of modules 1 and 3). NaN = not measured.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from threadpoolctl import threadpool_limits

from irtrack.records.errors import ConfigError

N_STATIONS = 12
CONTROLLED = (2, 3)  # module 2, channels 3 and 4 (0-based stations)
NEIGHBOURS = (1, 4)  # the adjacent stations of modules 1 and 3 (0-based)
MAX_NOISE_MM = 100.0  # the model sensor's noise: far beyond the wing's few mm of travel
MAX_LATENCY_S = 1.0  # and its latency: 60 frames at 60 Hz


@dataclass(frozen=True)
class SensorSample:
    """One camera frame's measurement: z_mm (12,) NaN where not measured; processing_s: time
    from the exposure midpoint until the measurement is available on the host, s."""

    z_mm: np.ndarray
    processing_s: float


class Sensor(Protocol):
    """What the loop needs from a sensor (model or vision)."""

    frame_rate_hz: float

    def observe(self, frame: int, t_mid_s: float, z_true_mm: np.ndarray) -> SensorSample:
        """Measure frame ``frame`` whose exposure midpoint is t_mid_s, given the true z (12,)."""
        ...


class ModelSensor:
    """Measurement model standing in for vision: z_true + N(0, noise_mm^2), available after
    latency_s +- uniform jitter_s. Seeded: the same seed gives the same samples."""

    def __init__(
        self, frame_rate_hz: float = 250.0, noise_mm: float = 0.05, latency_s: float = 0.006,
        jitter_s: float = 0.0005, seed: int = 0, faults=None,
    ) -> None:
        if frame_rate_hz <= 0:
            raise ConfigError(f"frame_rate_hz must be > 0, found {frame_rate_hz}")
        if not (0 <= noise_mm <= MAX_NOISE_MM and 0 <= jitter_s <= latency_s <= MAX_LATENCY_S):
            raise ConfigError(
                f"need 0 <= noise_mm <= {MAX_NOISE_MM:g} and 0 <= jitter_s <= latency_s <="
                f" {MAX_LATENCY_S:g}, found noise_mm={noise_mm}, latency_s={latency_s},"
                f" jitter_s={jitter_s}"
            )
        self.frame_rate_hz = float(frame_rate_hz)
        self.noise_mm, self.latency_s, self.jitter_s = noise_mm, latency_s, jitter_s
        self.rng = np.random.default_rng(seed)
        self.faults = faults  # faults.FaultSchedule or None: processing-spike applies here
        if faults is not None:
            camera = [f.spec for f in faults.faults if f.kind.where == "camera"]
            if camera:
                raise ConfigError(f"fault(s) {camera} need the cameras: use the vision sensor")

    def observe(self, frame: int, t_mid_s: float, z_true_mm: np.ndarray) -> SensorSample:
        noise = self.rng.normal(0.0, self.noise_mm, N_STATIONS) if self.noise_mm else 0.0
        lat = self.latency_s + (self.rng.uniform(-self.jitter_s, self.jitter_s)
                                if self.jitter_s else 0.0)
        spike = self.faults.processing_spike_s(t_mid_s) if self.faults else None
        return SensorSample(np.asarray(z_true_mm, float) + noise, lat if spike is None else spike)


@dataclass(frozen=True)
class Disturbance:
    """Open-loop servo commands of modules 1 and 3 (Sun et al. 2022): module 1 at 20 deg,
    5 rad/s, phase 0; module 3 at 25 deg, 10 rad/s, phase pi/2; on during [t_on_s, t_off_s)."""

    t_on_s: float = 4.0
    t_off_s: float = np.inf
    modules: tuple[tuple[int, float, float, float], ...] = (
        (0, 20.0, 5.0, 0.0),  # (module index 0-based, amplitude deg, omega rad/s, phase rad)
        (2, 25.0, 10.0, np.pi / 2),
    )

    def commands_deg(self, t_s: float) -> np.ndarray:
        """(12,) servo commands, deg, at time t_s (zero when off)."""
        u = np.zeros(N_STATIONS)
        if self.t_on_s <= t_s < self.t_off_s:
            for module, amp, omega, phase in self.modules:
                u[2 * module : 2 * module + 2] = amp * np.sin(omega * (t_s - self.t_on_s) + phase)
        return u


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the loop (s, Hz). Defaults: SPEC.md (250 FPS cameras, 60 Hz link)."""

    duration_s: float = 10.0
    link_rate_hz: float = 60.0
    exposure_s: float = 1.0 / 750.0
    command_delay_s: float = 0.0
    packet_loss: float = 0.0
    controlled_stations: tuple[int, ...] = CONTROLLED
    extra_stations: tuple[int, ...] = ()
    frames: str = "every"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.frames not in ("every", "newest"):
            raise ConfigError(f"frames must be 'every' or 'newest', found {self.frames!r}")
        if self.duration_s <= 0:
            raise ConfigError(f"duration_s must be > 0, found {self.duration_s}")
        if self.link_rate_hz <= 0:
            raise ConfigError(f"link_rate_hz must be > 0, found {self.link_rate_hz}")
        if not 0.0 <= self.packet_loss < 1.0:
            raise ConfigError(f"packet_loss must be in [0, 1), found {self.packet_loss}")
        if self.exposure_s < 0 or self.command_delay_s < 0:
            raise ConfigError(
                f"exposure_s and command_delay_s must be >= 0, found {self.exposure_s}, "
                f"{self.command_delay_s}"
            )
        if not self.controlled_stations:
            raise ConfigError("controlled_stations must name at least one station (0..11)")
        for name in ("controlled_stations", "extra_stations"):
            if any(not 0 <= s < N_STATIONS for s in getattr(self, name)):
                raise ConfigError(f"{name} must be in 0..11, found {getattr(self, name)}")


class LoopController(Protocol):
    """controller.Controller: step(y (p,), y_ref (p,), ref_preview (H+1, p) | None) -> u (m,)."""

    preview_steps: int
    held: bool

    def step(self, y, y_ref, ref_preview=None) -> np.ndarray: ...


@dataclass
class LoopResult:
    """Dense time series of one closed-loop run. K control samples (link ticks), F camera
    frames, n fine plant steps. NaN where a value does not exist (no sample yet, not fresh)."""

    # per link tick (K,)
    t_s: np.ndarray  # tick time, s
    fresh: np.ndarray  # (K,) bool: a new measurement arrived and the controller ran
    held: np.ndarray  # (K,) bool: the controller held its command (NaN measurement)
    sample_frame: np.ndarray  # (K,) float: frame index used (NaN if none)
    sample_t_mid_s: np.ndarray  # (K,) exposure midpoint of that frame, s
    age_s: np.ndarray  # (K,) t_s - sample_t_mid_s: measurement age at control time, s
    z_ref_mm: np.ndarray  # (K, c) reference of the c controlled stations at t_s
    z_measured_mm: np.ndarray  # (K, c) measurement used by the controller
    z_true_mm: np.ndarray  # (K, 12) true z at t_s
    u_deg: np.ndarray  # (K, 12) servo commands sent at t_s
    rls_error_mm: np.ndarray  # (K, c) RLS a-priori prediction error (NaN if no RLS/update)
    # per camera frame (F,)
    frame_t_mid_s: np.ndarray
    frame_z_measured_mm: np.ndarray  # (F, 12)
    frame_z_true_mm: np.ndarray  # (F, 12) at t_mid
    frame_z_ref_mm: np.ndarray  # (F, c) reference at t_mid
    frame_processing_s: np.ndarray  # (F,) processing latency reported by the sensor
    # fine plant trajectory
    fine_t_s: np.ndarray  # (n,)
    fine_z_mm: np.ndarray  # (n, 12)
    controlled_stations: tuple[int, ...] = CONTROLLED
    timing: dict = field(default_factory=dict)


Reference = Callable[[np.ndarray], np.ndarray]  # t (k,) s -> (k, c) mm


def one_blas_thread():
    """BLAS on one thread while a loop runs (simulated or real time): a controller step's
    matrix updates are small (the paper's RLS: n = 200), and OpenBLAS threads them at a
    cost of ~80x on a 2-core host (0.034 vs 2.8 ms per update, measured); one thread
    everywhere also keeps the floating-point order, hence every figure, the same on every
    machine. A context manager (threadpoolctl)."""
    return threadpool_limits(limits=1, user_api="blas")


def run_loop(
    plant, sensor: Sensor, controller: LoopController, reference: Reference,
    config: LoopConfig | None = None, disturbance: Disturbance | None = None,
    u_fixed_deg: np.ndarray | None = None,
) -> LoopResult:
    """Run the closed loop for config.duration_s; see the module docstring for the time line.

    plant: synthetic_data.plant.MorphingPlant-like (h, advance(u (12,), n, out), z_mm).
    reference(t (k,)) -> (k, c) mm for the c controlled stations. u_fixed_deg (12,): commands of
    the stations neither controlled nor disturbed (default 0).
    """
    cfg = config or LoopConfig()
    h = plant.h
    n_fine = int(round(cfg.duration_s / h))
    n_ticks = int(np.floor(cfg.duration_s * cfg.link_rate_hz)) + 1
    tick_step = np.round(np.arange(n_ticks) / cfg.link_rate_hz / h).astype(int)
    # ticks off the fine grid are rounded to the nearest fine step; t_s records the real time
    delay_steps = int(round(cfg.command_delay_s / h))
    fps = sensor.frame_rate_hz
    n_frames = int(np.floor((cfg.duration_s - cfg.exposure_s) * fps))
    frame_t_mid = np.arange(n_frames) / fps + cfg.exposure_s / 2
    rng = np.random.default_rng(cfg.seed)
    faults = getattr(sensor, "faults", None) or None
    controlled = list(cfg.controlled_stations)
    n_c = len(controlled)
    measured = [*controlled, *cfg.extra_stations]  # what the controller receives as y
    preview_steps = int(getattr(controller, "preview_steps", 0))

    fine_z = np.empty((n_fine + 1, N_STATIONS))
    fine_z[0] = plant.z_mm
    f_meas = np.full((n_frames, N_STATIONS), np.nan)
    f_true = np.full((n_frames, N_STATIONS), np.nan)
    f_proc = np.full(n_frames, np.nan)
    f_avail = np.full(n_frames, np.inf)
    k_fresh = np.zeros(n_ticks, bool)
    k_held = np.zeros(n_ticks, bool)
    k_frame = np.full(n_ticks, np.nan)
    k_tmid = np.full(n_ticks, np.nan)
    k_meas = np.full((n_ticks, n_c), np.nan)
    k_true = np.full((n_ticks, N_STATIONS), np.nan)
    k_u = np.full((n_ticks, N_STATIONS), np.nan)
    k_eps = np.full((n_ticks, n_c), np.nan)
    t_ticks = tick_step * h
    k_ref = np.asarray(reference(t_ticks), dtype=float)

    base = np.zeros(N_STATIONS) if u_fixed_deg is None else np.asarray(u_fixed_deg, float)
    u_ctrl = np.zeros(n_c)
    u_now = base.copy()
    pending: list[tuple[int, np.ndarray]] = []  # (fine step at which it applies, u (12,))
    step = 0
    next_frame = 0
    last_sent = -1

    def advance_to(target: int) -> None:
        nonlocal step, u_now
        while step < target:
            while pending and pending[0][0] <= step:
                u_now = pending.pop(0)[1]
            stop = target if not pending else min(target, pending[0][0])
            stop = max(stop, step + 1)
            plant.advance(u_now, stop - step, out=fine_z[step + 1 : stop + 1])
            step = stop

    last_measured = -1
    last_processing_s = 0.0
    last_age = 0.0  # measurement age at the last fresh tick, s

    def measure(f: int) -> None:
        """Sensor sample of frame f: z_true at its exposure midpoint, measured."""
        nonlocal last_processing_s
        tm = frame_t_mid[f]
        x = tm / h
        i0 = int(np.floor(x))
        w = x - i0
        z_true = fine_z[i0] * (1 - w) + fine_z[min(i0 + 1, step)] * w
        sample = sensor.observe(f, float(tm), z_true)
        f_true[f] = z_true
        f_meas[f] = sample.z_mm
        f_proc[f] = last_processing_s = sample.processing_s
        f_avail[f] = tm + sample.processing_s

    for k in range(n_ticks):
        ts = int(min(tick_step[k], n_fine))
        advance_to(ts)
        t_now = ts * h
        # camera frames exposed by now (their data may arrive later)
        exposed = next_frame
        while exposed < n_frames and frame_t_mid[exposed] + cfg.exposure_s / 2 <= t_now:
            exposed += 1
        if cfg.frames == "every":  # the host measures every frame
            for f in range(next_frame, exposed):
                measure(f)
        else:  # the host measures the newest frame that can be ready for this tick
            f = exposed - 1
            while f > last_measured and frame_t_mid[f] + last_processing_s > t_now + 1e-12:
                f -= 1
            if f > last_measured:
                measure(f)
                if f_avail[f] > t_now + 1e-12 and f - 1 > last_measured:
                    measure(f - 1)
                last_measured = f
        next_frame = exposed
        k_true[k] = fine_z[ts]
        # newest available frame at this tick
        ready = np.nonzero(f_avail[:next_frame] <= t_now + 1e-12)[0]
        newest = int(ready[-1]) if ready.size else -1
        fresh = newest > last_sent and (cfg.packet_loss == 0.0 or rng.random() >= cfg.packet_loss)
        if fresh and faults is not None and faults.packet_lost(k, t_now):
            fresh = False
        dist = np.zeros(N_STATIONS) if disturbance is None else disturbance.commands_deg(t_now)
        if fresh:
            last_sent = newest
            tm = frame_t_mid[newest]
            last_age = t_now - tm
            y = f_meas[newest, measured]
            if faults is not None and faults.measurement_nan(t_now):
                y = np.full(len(measured), np.nan)
            preview = None
            if preview_steps:
                tp = tm + np.arange(preview_steps + 1) / cfg.link_rate_hz
                preview = np.asarray(reference(tp), dtype=float)
            u_ctrl = np.asarray(controller.step(y, k_ref[k], preview), dtype=float)
            k_fresh[k] = True
            k_held[k] = bool(getattr(controller, "held", False))
            k_frame[k], k_tmid[k] = newest, tm
            k_meas[k] = y[:n_c]
            eps = getattr(controller, "last_eps", None)
            if eps is not None:
                k_eps[k] = np.asarray(eps)[:n_c]
        elif last_sent >= 0:  # no sample this tick: the controller steps on a missing one
            preview = None
            if preview_steps:  # as of the time the missing sample would have been taken
                tp = t_now - last_age + np.arange(preview_steps + 1) / cfg.link_rate_hz
                preview = np.asarray(reference(tp), dtype=float)
            u_ctrl = np.asarray(controller.step(np.full(len(measured), np.nan), k_ref[k],
                                                preview), dtype=float)
            k_held[k] = bool(getattr(controller, "held", True))
        u_cmd = base + dist
        u_cmd[controlled] = u_ctrl
        k_u[k] = u_cmd
        pending.append((ts + delay_steps, u_cmd.copy()))
        pending.sort(key=lambda item: item[0])
    advance_to(n_fine)
    f_ref = np.asarray(reference(frame_t_mid), dtype=float)
    age = t_ticks - k_tmid
    return LoopResult(
        t_s=t_ticks, fresh=k_fresh, held=k_held, sample_frame=k_frame, sample_t_mid_s=k_tmid,
        age_s=age, z_ref_mm=k_ref, z_measured_mm=k_meas, z_true_mm=k_true, u_deg=k_u,
        rls_error_mm=k_eps, frame_t_mid_s=frame_t_mid, frame_z_measured_mm=f_meas,
        frame_z_true_mm=f_true, frame_z_ref_mm=f_ref, frame_processing_s=f_proc,
        fine_t_s=np.arange(n_fine + 1) * h, fine_z_mm=fine_z,
        controlled_stations=tuple(controlled),
        timing={
            "plant_step_s": h, "link_rate_hz": cfg.link_rate_hz,
            "frame_rate_hz": fps, "exposure_s": cfg.exposure_s,
            "command_delay_s": delay_steps * h, "packet_loss": cfg.packet_loss,
        },
    )
