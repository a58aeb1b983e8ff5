"""The loop's measurements from a NatNet stream (Motive, or irtrack-serve), through the PyPI
`natnet` client: `irtrack-run --sensor natnet --natnet-server HOST:PORT`.

Per NatNet frame (the client's receiving thread):
  1. the marker set named after the scene (else the first that names every marker F_B and
     z need), its positions [m] mapped to the scene's markers by the names of the model
     definitions -> (n_markers, 3) mm, NaN where absent;
  2. F_B: fitted to the scene's F_B markers (`body_frame="markers"`, what irtrack itself does;
     right for any NatNet source), or the pose of the rigid body named `rigid_body`
     (`body_frame="rigid-body"`: irtrack-serve streams F_B so; a Motive rigid body is F_B
     only if its pivot and axes were set to F_B's);
  3. z_i = F_B z of station i's trailing-edge marker minus its baseline: the scene's nominal
     value, or the mean over a capture with the wing held unmorphed (`begin_baseline`,
     `end_baseline`: irtrack-run --natnet-baseline-s);
  4. timing: latency = (transmit - mid-exposure) / clock frequency (Motive's definition),
     the frequency estimated from the stamps against the frame timestamps [s]. The source's
     clock is mapped onto this host's by the smallest (arrival - transmit) seen so far, so
     that the exposure midpoints keep the source's spacing (no arrival jitter) and a frame's
     age on this host = arrival - transmit above that minimum + latency (the network's
     smallest transit, ~0.1 ms on a LAN, is not seen and not counted).

The sensor runs in real time: `latest()` is the newest sample; irtrack.closedloop.realtime.loop
runs the loop on it. It is registered as sensor "natnet" of the closed loop's factories, so
that a Scenario may name it; the simulated loop (loop.run_loop) cannot drive it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from irtrack.body.bodyframe import Baseline, BodyFrame
from irtrack.body.geometry import euler_from_rotation
from irtrack.closedloop.experiments.factories import register_sensor
from irtrack.links.natnet.model import WING_BOX_NAME, rotation_from_quaternion
from irtrack.records.errors import ConfigError, IrtrackError
from irtrack.records.markers import MarkerLayout

CLOCK_WINDOW_S = 0.5  # frames spanning this long before the stamps' frequency is trusted


class NatNetSensorError(IrtrackError):
    """No NatNet server, or a stream that does not carry the scene's markers."""


@dataclass(frozen=True, eq=False)
class NatNetSample:
    """One NatNet frame, measured.

    index: running count of frames received (a new index = a new sample); frame_number: the
    source's; t_mid_s: exposure midpoint on this host's clock [s]; latency_s: the source's
    transmit - mid-exposure [s]; z_mm: (n_stations,) NaN where not seen.
    """

    index: int
    frame_number: int
    t_mid_s: float
    latency_s: float
    z_mm: np.ndarray


@dataclass
class NatNetStats:
    frames: int = 0
    frames_before_model: int = 0
    frame_number_gaps: int = 0
    errors: int = 0
    last_error: str = ""


def parse_server(text: str, default_port: int = 1510) -> tuple[str, int]:
    """'HOST:PORT' or 'HOST' -> (host, command port)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(default_port)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--natnet-server {text!r}: expected HOST:PORT (the command port,"
                          " Motive's 1510), e.g. 127.0.0.1:1510")
    return host, int(port)


def _is_loopback(host: str) -> bool:
    return host == "localhost" or host.startswith("127.")


@dataclass
class _Model:
    """What the model definitions tell: which marker set, its mapping, the rigid body's id,
    the devices' channel names."""

    marker_set: str
    index: np.ndarray  # (n_layout,) position of each scene marker in the set, -1 if absent
    rigid_body_id: int | None
    devices: dict = field(default_factory=dict)  # id -> (name, channel names)


class NatNetSensor:
    """Real-time sensor over NatNet.

    Args:
        server: 'HOST:PORT' of the NatNet command port.
        layout: the scene (marker names, F_B markers, stations; default the SmartX wing).
        body_frame: "markers" or "rigid-body" (module docstring).
        rigid_body: name of the F_B rigid body (body_frame="rigid-body").
        data_port: the data port (default the command port + 1).
        local_address: this host's address on the rig network (default 127.0.0.1 for a
            server on this machine, else any).
        multicast_group: read data from this group instead of unicast.
        clock: this host's clock [s].
    """

    realtime = True

    def __init__(self, server: str = "127.0.0.1:1510", layout: MarkerLayout | None = None,
                 body_frame: str = "markers", rigid_body: str = WING_BOX_NAME,
                 data_port: int | None = None, local_address: str | None = None,
                 multicast_group: str | None = None, clock=time.monotonic):
        if body_frame not in ("markers", "rigid-body"):
            raise ConfigError(f"body_frame must be 'markers' or 'rigid-body', found"
                              f" {body_frame!r}")
        if layout is None:
            from synthetic_data.wing import default_layout

            layout = default_layout()
        self.host, self.command_port = parse_server(server)
        self.data_port = self.command_port + 1 if data_port is None else int(data_port)
        self.local_address = local_address or ("127.0.0.1" if _is_loopback(self.host)
                                               else "0.0.0.0")
        self.multicast_group = multicast_group
        self.layout, self.body_frame, self.rigid_body = layout, body_frame, rigid_body
        self.baseline = Baseline(layout, fit="rigid")
        self._te = layout.trailing_edge_indices
        self._ref_z = layout.body_mm[self._te, 2]
        self._capture: list | None = None  # F_B shapes collected for a baseline
        self.clock = clock
        self.frame_rate_hz = float("nan")
        self.stats = NatNetStats()
        self.samples: list[NatNetSample] = []
        self.device_values: dict[str, dict[str, float]] = {}
        self._lock = threading.Lock()
        self._model: _Model | None = None
        self._model_error: str | None = None
        self._clock0: tuple[int, float] | None = None  # (mid-exposure ticks, timestamp s)
        self._clock_hz: float | None = None
        self._offset_s = np.inf  # this host's clock - the source's [s], smallest seen
        self._last_number: int | None = None
        self._arrivals = (0, 0.0, 0.0)  # frames received, first and last arrival [s]
        self._client = None

    # -- the protocol of loop.Sensor, refused
    def observe(self, frame, t_mid_s, z_true_mm):
        raise ConfigError("the natnet sensor measures a real stream in real time; run it with"
                          " irtrack-run --sensor natnet --natnet-server HOST:PORT (the"
                          " simulated loop cannot drive it)")

    # -- lifetime
    def start(self, timeout_s: float = 60.0) -> None:
        """Connect, read the model definitions, wait until the stamps' clock is known."""
        from natnet import NatNetClient

        self._client = NatNetClient(
            server_ip_address=self.host, local_ip_address=self.local_address,
            multicast_address=self.multicast_group or "239.255.42.99",
            command_port=self.command_port, data_port=self.data_port,
            use_multicast=self.multicast_group is not None)
        self._client.on_data_description_received_event.handlers.append(self._on_model)
        self._client.on_data_frame_received_event.handlers.append(self._on_frame)
        where = f"{self.host}:{self.command_port}"
        try:
            self._client.connect(timeout=min(timeout_s, 5.0))
        except TimeoutError:
            self.close()
            raise NatNetSensorError(f"no NatNet server answered at {where}; start irtrack-serve"
                                    " (or Motive's data streaming) there, or pass"
                                    " --natnet-server HOST:PORT") from None
        except OSError as exc:
            self.close()
            raise NatNetSensorError(f"cannot reach the NatNet server {where}: {exc}") from None
        self._client.run_async()
        t0 = self.clock()
        asked = -1.0
        while self._clock_hz is None or self._model is None:
            now = self.clock()
            if self._model_error is not None:
                self.close()
                raise NatNetSensorError(f"the stream of {where} does not fit:"
                                        f" {self._model_error}")
            if now - t0 > timeout_s:
                self.close()
                raise NatNetSensorError(self._start_failure(where, timeout_s))
            if self._model is None and now - asked > 0.5:
                self._client.request_modeldef()
                asked = now
            time.sleep(0.01)

    def _start_failure(self, where: str, timeout_s: float) -> str:
        if self.stats.last_error:
            return f"the stream of {where} does not fit: {self.stats.last_error}"
        if self._model is None:
            return (f"the NatNet server {where} sent no model definitions in {timeout_s:g} s;"
                    " enable streaming of marker sets (Motive: Streaming pane)")
        return (f"the NatNet server {where} streamed {self.stats.frames} frames in"
                f" {timeout_s:g} s; is it paused (Motive: live mode or playback)?")

    def close(self) -> None:
        """Stop the client's threads and close its sockets (idempotent)."""
        client, self._client = self._client, None
        if client is not None:
            client.shutdown()

    def __enter__(self) -> NatNetSensor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the newest sample
    def latest(self) -> NatNetSample | None:
        with self._lock:
            return self.samples[-1] if self.samples else None

    @property
    def marker_set(self) -> str | None:
        """The name of the marker set measured (None before the model definitions)."""
        return None if self._model is None else self._model.marker_set

    @property
    def clock_hz(self) -> float | None:
        """The source's high-resolution clock frequency [ticks/s], estimated."""
        return self._clock_hz

    # -- the client's thread
    def _on_model(self, descs) -> None:
        try:
            model = self._map_model(descs)
        except NatNetSensorError as exc:
            self._model_error = self.stats.last_error = str(exc)
            return
        with self._lock:
            self._model = model

    def _map_model(self, descs) -> _Model:
        names = self.layout.names
        sets = list(descs.marker_sets)
        needed = {names[i] for i in self._te} | set(self.layout.body_frame_markers)
        chosen = next((s for s in sets if s.name.lower() == self.layout.name.lower()), None)
        chosen = chosen or next((s for s in sets if needed <= set(s.marker_names)), None)
        if chosen is None:
            raise NatNetSensorError(
                f"no marker set named {self.layout.name!r} or naming the F_B and trailing-edge"
                f" markers (marker sets: {[s.name for s in sets]}); name the Motive marker set"
                " and its markers as in the scene file")
        where = {n: k for k, n in enumerate(chosen.marker_names)}
        missing = sorted(needed - set(where))
        if missing:
            raise NatNetSensorError(f"marker set {chosen.name!r} lacks {missing}; label them"
                                    " as in the scene file")
        index = np.array([where.get(n, -1) for n in names])
        body = next((b.id_num for b in descs.rigid_bodies if b.name == self.rigid_body), None)
        if self.body_frame == "rigid-body" and body is None:
            raise NatNetSensorError(f"no rigid body named {self.rigid_body!r} (rigid bodies:"
                                    f" {[b.name for b in descs.rigid_bodies]}); stream it, or"
                                    " fit F_B to the markers (--natnet-body-frame markers)")
        devices = {d.id_num: (d.name, tuple(d.channel_names)) for d in descs.devices}
        return _Model(chosen.name, index, body, devices)

    def _on_frame(self, frame) -> None:
        t_rx = self.clock()
        try:
            self._measure(frame, t_rx)
        except Exception as exc:  # noqa: BLE001 - the client's thread must keep running
            self.stats.errors += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"

    def _measure(self, frame, t_rx: float) -> None:
        model = self._model
        if model is None:
            self.stats.frames_before_model += 1
            return
        self._arrivals = (self._arrivals[0] + 1, self._arrivals[1] or t_rx, t_rx)
        n_rx, first, last = self._arrivals
        if n_rx > 1 and last > first:
            self.frame_rate_hz = (n_rx - 1) / (last - first)
        sfx = frame.suffix
        hz = self._estimate_clock(sfx.stamp_camera_mid_exposure, sfx.timestamp)
        if hz is None:
            return
        points = self._points_mm(frame, model)
        z = self._z_mm(frame, model, points)
        latency = (sfx.stamp_transmit - sfx.stamp_camera_mid_exposure) / hz
        t_transmit = (sfx.stamp_transmit - self._clock0[0]) / hz
        self._offset_s = min(self._offset_s, t_rx - t_transmit)
        t_mid = (sfx.stamp_camera_mid_exposure - self._clock0[0]) / hz + self._offset_s
        number = frame.prefix.frame_number
        if self._last_number is not None and number > self._last_number + 1:
            self.stats.frame_number_gaps += 1
        self._last_number = number
        for dev in frame.devices or ():
            name, channels = model.devices.get(dev.id_num, (str(dev.id_num), ()))
            values = [c[-1] if len(c) else float("nan") for c in dev.channel_arrays]
            self.device_values[name] = dict(zip(channels or range(len(values)), values,
                                                strict=False))
        with self._lock:
            self.stats.frames += 1
            sample = NatNetSample(self.stats.frames, number, t_mid, latency, z)
            self.samples.append(sample)

    def _estimate_clock(self, mid_ticks: int, timestamp_s: float) -> float | None:
        if self._clock0 is None:
            self._clock0 = (mid_ticks, timestamp_s)
        span = timestamp_s - self._clock0[1]
        if self._clock_hz is None and span >= CLOCK_WINDOW_S:
            self._clock_hz = (mid_ticks - self._clock0[0]) / span
        return self._clock_hz

    def _points_mm(self, frame, model: _Model) -> np.ndarray:
        sets = [s for s in frame.marker_sets if s.model_name == model.marker_set]
        n = len(self.layout)
        if not sets:
            return np.full((n, 3), np.nan)
        pos = np.asarray(sets[0].marker_pos_list, dtype=np.float64).reshape(-1, 3) * 1000.0
        ok = (model.index >= 0) & (model.index < len(pos))
        points = np.full((n, 3), np.nan)
        points[ok] = pos[model.index[ok]]
        return points

    def _z_mm(self, frame, model: _Model, points: np.ndarray) -> np.ndarray:
        n = len(self.layout)
        if self.body_frame == "markers":
            shape = self.baseline.shape(points)
            body_mm, z = shape.points_body_mm, shape.z_mm
        else:
            rb = next((b for b in frame.rigid_bodies if b.id_num == model.rigid_body_id), None)
            if rb is None or not rb.tracking_valid or not np.all(np.isfinite(rb.rot)):
                body_mm = np.full((n, 3), np.nan)
            else:
                R = rotation_from_quaternion(rb.rot)
                bf = BodyFrame(R, np.asarray(rb.pos) * 1000.0, euler_from_rotation(R), np.nan)
                body_mm = bf.to_body(points)
            z = body_mm[self._te, 2] - self._ref_z
        capture = self._capture
        if capture is not None:
            capture.append(body_mm)
        return z

    # -- the baseline (unmorphed shape) z is measured against
    def begin_baseline(self) -> None:
        """Start collecting every marker's F_B position (the wing held unmorphed)."""
        self._capture = []

    def end_baseline(self) -> int:
        """Make the mean F_B shape collected since begin_baseline the reference of z (as
        irtrack-track --baseline-frames does); returns the frames it averaged.
        NatNetSensorError when a trailing-edge marker was never seen."""
        with self._lock:
            frames, self._capture = list(self._capture or []), None
        if not frames:
            raise NatNetSensorError("no frame while the baseline was captured; is the stream"
                                    " running?")
        body = np.array(frames)
        unseen = [self.layout.names[i] for i in self._te if np.isnan(body[:, i, 2]).all()]
        if unseen:
            raise NatNetSensorError(f"trailing-edge marker(s) {unseen} never seen while the"
                                    " baseline was captured; check their LEDs and labels")
        baseline = Baseline.capture(self.layout, body, fit="rigid")
        self.baseline, self._ref_z = baseline, baseline.body_mm[self._te, 2]
        return len(frames)


def make_natnet_sensor(scenario, params) -> NatNetSensor:
    """Sensor "natnet" of the closed loop's factories: a NatNetSensor on 127.0.0.1:1510 (the
    CLI passes its --natnet-server)."""
    return NatNetSensor()


register_sensor("natnet", make_natnet_sensor)
