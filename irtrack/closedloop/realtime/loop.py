"""The closed loop in real time: a NatNet sensor in, servo lines out, on the wall clock.

    run_realtime(sensor, link, controller, reference, config) -> loop.LoopResult

Each link tick k (60 Hz: t_k = k / link_rate_hz after the start, slept to on the host's
clock) takes the sensor's newest sample; when it is new since the last tick (a fresh
sample), the controller steps on it, as in loop.run_loop, with the reference previewed from
the sample's exposure midpoint. The command of every servo (the controlled pair, the
disturbance of modules 1 and 3, the rest at u_fixed_deg) goes out on the link at every tick;
after the last tick the link sends neutral (0 deg) once, and the far end's watchdog covers a
host that stops sending.

Unlike loop.run_loop this is not a simulation: the plant is on the other side of the link,
its true z is not known here (NaN in the result), and two runs differ by the timing of the
host and the network. Times in the result are seconds since the first tick; the per-frame
arrays are the frames the sensor received; `timing["late_ticks"]` counts ticks the host
reached more than half a period late.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from irtrack.closedloop.sim.loop import (
    CONTROLLED,
    N_STATIONS,
    Disturbance,
    LoopResult,
    one_blas_thread,
)
from irtrack.records.errors import ConfigError


@dataclass(frozen=True)
class RealtimeConfig:
    """duration_s: run length [s]; link_rate_hz: control and command rate [Hz];
    controlled_stations / extra_stations: as loop.LoopConfig's (0-based)."""

    duration_s: float = 15.0
    link_rate_hz: float = 60.0
    controlled_stations: tuple[int, int] = CONTROLLED
    extra_stations: tuple[int, ...] = ()

    def __post_init__(self):
        if not self.duration_s > 0 or not self.link_rate_hz > 0:
            raise ConfigError(f"duration_s and link_rate_hz must be > 0, found"
                              f" {self.duration_s}, {self.link_rate_hz}")


def run_realtime(sensor, link, controller, reference, config: RealtimeConfig | None = None,
                 disturbance: Disturbance | None = None, u_fixed_deg=None,
                 clock=time.monotonic, sleep=time.sleep) -> LoopResult:
    """Run the loop for config.duration_s of wall-clock time (module docstring).

    sensor: NatNetSensor-like (latest() -> sample with index, frame_number, t_mid_s [clock
    s], latency_s, z_mm; samples: every sample received). link: ServoSender-like
    (send(angles (12,) deg) -> bool). reference(t (k,) s) -> (k, 2) mm.
    """
    cfg = config or RealtimeConfig()
    period = 1.0 / cfg.link_rate_hz
    n_ticks = int(np.floor(cfg.duration_s * cfg.link_rate_hz)) + 1
    ci, cj = cfg.controlled_stations
    measured = [ci, cj, *cfg.extra_stations]
    preview_steps = int(getattr(controller, "preview_steps", 0))
    base = np.zeros(N_STATIONS) if u_fixed_deg is None else np.asarray(u_fixed_deg, float)

    t_tick = np.full(n_ticks, np.nan)
    k_fresh = np.zeros(n_ticks, bool)
    k_held = np.zeros(n_ticks, bool)
    k_frame = np.full(n_ticks, np.nan)
    k_tmid = np.full(n_ticks, np.nan)
    k_ref = np.full((n_ticks, 2), np.nan)
    k_meas = np.full((n_ticks, 2), np.nan)
    k_u = np.full((n_ticks, N_STATIONS), np.nan)
    k_eps = np.full((n_ticks, 2), np.nan)
    u_ctrl = np.zeros(2)
    last_index = -1
    late = 0
    first_sample = len(sensor.samples)
    with one_blas_thread():  # the controller's step, single-threaded
        t0 = clock()
        for k in range(n_ticks):
            due = t0 + k * period
            now = clock()
            if now < due:
                sleep(due - now)
                now = clock()
            late += now - due > period / 2
            t = now - t0
            t_tick[k] = t
            k_ref[k] = np.asarray(reference(np.array([t])), dtype=float)[0]
            sample = sensor.latest()
            if sample is not None and sample.index > last_index:
                last_index = sample.index
                tm = sample.t_mid_s - t0
                preview = None
                if preview_steps:
                    preview = np.asarray(reference(tm + np.arange(preview_steps + 1) * period),
                                         dtype=float)
                y = np.asarray(sample.z_mm, dtype=float)[measured]
                u_ctrl = np.asarray(controller.step(y, k_ref[k], preview), dtype=float)
                k_fresh[k] = True
                k_held[k] = bool(getattr(controller, "held", False))
                k_frame[k], k_tmid[k] = sample.frame_number, tm
                k_meas[k] = y[:2]
                eps = getattr(controller, "last_eps", None)
                if eps is not None:
                    k_eps[k] = np.asarray(eps)[:2]
            u_cmd = base + (np.zeros(N_STATIONS) if disturbance is None
                            else disturbance.commands_deg(t))
            u_cmd[ci], u_cmd[cj] = u_ctrl
            k_u[k] = u_cmd
            link.send(u_cmd)
    link.send(np.zeros(N_STATIONS))  # neutral once at the end

    frames, t_last = [], t0
    for s in sorted(sensor.samples[first_sample:], key=lambda s: s.t_mid_s):
        if s.t_mid_s > t_last:  # strictly increasing exposure times
            frames.append(s)
            t_last = s.t_mid_s
    f_tmid = np.array([s.t_mid_s - t0 for s in frames])
    f_z = np.array([s.z_mm for s in frames]).reshape(-1, N_STATIONS)
    f_ref = np.asarray(reference(f_tmid), dtype=float).reshape(-1, 2)
    return LoopResult(
        t_s=t_tick, fresh=k_fresh, held=k_held, sample_frame=k_frame, sample_t_mid_s=k_tmid,
        age_s=t_tick - k_tmid, z_ref_mm=k_ref, z_measured_mm=k_meas,
        z_true_mm=np.full((n_ticks, N_STATIONS), np.nan), u_deg=k_u, rls_error_mm=k_eps,
        frame_t_mid_s=f_tmid, frame_z_measured_mm=f_z,
        frame_z_true_mm=np.full_like(f_z, np.nan), frame_z_ref_mm=f_ref,
        frame_processing_s=np.array([s.latency_s for s in frames]),
        fine_t_s=np.zeros(0), fine_z_mm=np.zeros((0, N_STATIONS)),
        controlled_stations=(ci, cj),
        timing={"clock": "wall (real time)", "link_rate_hz": cfg.link_rate_hz,
                "frame_rate_hz": float(getattr(sensor, "frame_rate_hz", np.nan)),
                "late_ticks": int(late), "wall_s": float(clock() - t0)},
    )


def capture_baseline(sensor, link, duration_s: float, link_rate_hz: float = 60.0,
                     clock=time.monotonic, sleep=time.sleep) -> int:
    """Hold every servo at neutral (0 deg, sent at the link rate) for duration_s: the first
    half lets the wing settle, over the second the sensor averages the unmorphed shape that
    z is then measured against (sensor.begin_baseline / end_baseline). Returns the frames
    averaged."""
    if not duration_s > 0:
        raise ConfigError(f"baseline capture of {duration_s} s: expected > 0 s")
    t0 = clock()
    capturing = False
    for k in range(int(np.floor(duration_s * link_rate_hz)) + 1):
        due = t0 + k / link_rate_hz
        now = clock()
        if now < due:
            sleep(due - now)
        if not capturing and k / link_rate_hz >= duration_s / 2:
            sensor.begin_baseline()
            capturing = True
        link.send(np.zeros(N_STATIONS))
    if not capturing:
        sensor.begin_baseline()
    return sensor.end_baseline()
