"""Faults of a closed-loop run, each applied where it happens on the real system.

A fault is given as ``NAME[:PARAM]@START[+DURATION]`` (times in s; e.g. ``camera-dark:cam1@8+2``,
``link-loss:0.1@6``, ``camera-bumped:cam2@8``); without DURATION it lasts its kind's default
(``KINDS``), "rest" = to the end of the run. Where each is applied:

- camera (vision sensor, vision_sensor.VisionSensor): ``camera-dark`` (one camera delivers black
  frames; PARAM the camera, default cam1; 2 s), ``cameras-dark`` (all but PARAM cameras, default
  2, the kept ones drawn; 1 s), ``occlusion`` (a random PARAM share of the LEDs, default 0.1,
  hidden from every camera in each frame set), ``led-dead`` (LED PARAM stops emitting for the
  rest of the run; default te05, a trailing-edge LED; box_tip is a wing-box one), ``ghosts``
  (PARAM reflections, default 5, per camera and frame beside the LEDs' images), ``camera-bumped``
  (camera PARAM, default cam2, turned 0.5 deg about a drawn axis for the rest of the run: the
  sensor's camera monitor reports it and drops its sightings, then its continuous calibration
  re-estimates it from the markers the others track and uses it again), ``frame-drop``
  (camera PARAM, default cam3, misses a random 20 % of its frames);
- host (any sensor): ``processing-spike`` (the first frame set measured from START takes PARAM ms
  of processing, default 50);
- link (loop.run_loop): ``link-loss`` (a random PARAM share of the link packets lost, default
  0.1), ``link-burst`` (no packet for 0.2 s);
- controller input (loop.run_loop): ``measurement-nan`` (every sample the controller receives is
  NaN; 0.5 s) - the only fault applied to the controller's input directly.

Every draw comes from a generator seeded by (run seed, fault index, stream, frame or tick), so
a run with faults is a pure function of its seed, whatever the order of the calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irtrack.records.errors import ConfigError

CAMERA, HOST, LINK, MEASUREMENT = "camera", "host", "link", "measurement"
REST = math.inf
BUMP_DEG = 0.5
FRAME_DROP_SHARE = 0.2
_STREAM = 0x46_41_55  # seed stream of the fault draws


@dataclass(frozen=True)
class Kind:
    """A kind of fault: where it is applied, its default PARAM and duration [s] (REST = to the
    end of the run), what PARAM is, and whether it breaks something for good (lasting)."""

    where: str
    param: str | float | None
    duration_s: float
    param_doc: str
    lasting: bool = False


KINDS: dict[str, Kind] = {
    "camera-dark": Kind(CAMERA, "cam1", 2.0, "camera name"),
    "cameras-dark": Kind(CAMERA, 2.0, 1.0, "cameras kept (an integer >= 0)"),
    "occlusion": Kind(CAMERA, 0.1, REST, "share of the LEDs hidden per frame set (0..1)"),
    "led-dead": Kind(CAMERA, "te05", REST, "marker name", lasting=True),
    "ghosts": Kind(CAMERA, 5.0, REST, "reflections per camera and frame (an integer >= 1)"),
    "camera-bumped": Kind(CAMERA, "cam2", REST, "camera name", lasting=True),
    "frame-drop": Kind(CAMERA, "cam3", REST, "camera name"),
    "processing-spike": Kind(HOST, 50.0, 0.0, "processing time of the frame set, ms (> 0)"),
    "link-loss": Kind(LINK, 0.1, REST, "share of the packets lost (0..1)"),
    "link-burst": Kind(LINK, None, 0.2, "none"),
    "measurement-nan": Kind(MEASUREMENT, None, 0.5, "none"),
}
INTERMITTENT = ("occlusion", "ghosts", "frame-drop", "link-loss")  # drawn per frame or packet
NUMERIC = {"cameras-dark": (0, 100), "occlusion": (0, 1), "ghosts": (1, 1000),
           "processing-spike": (1e-3, 1000), "link-loss": (0, 1)}


@dataclass(frozen=True)
class Fault:
    """One fault: its kind's name, PARAM, start [s] and duration [s] (REST: to the end)."""

    name: str
    param: str | float | None
    start_s: float
    duration_s: float
    spec: str

    @property
    def kind(self) -> Kind:
        return KINDS[self.name]

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s

    def transient(self, run_s: float) -> bool:
        """Over before the run ends and breaking nothing for good: the loop should then
        recover (an intermittent fault given to the end of the run is not transient)."""
        return not self.kind.lasting and self.end_s < run_s


def _fail(spec: str, why: str) -> ConfigError:
    names = ", ".join(KINDS)
    return ConfigError(f"--fault {spec!r}: {why}; expected NAME[:PARAM]@START[+DURATION] with NAME"
                       f" one of {names}, e.g. camera-dark:cam1@8+2")


def parse_fault(spec: str) -> Fault:
    """'NAME[:PARAM]@START[+DURATION]' -> Fault; ConfigError naming what is wrong."""
    text = str(spec).strip()
    head, at, when = text.partition("@")
    name, _, param_text = head.partition(":")
    if not at:
        raise _fail(text, "no @START")
    if name not in KINDS:
        raise _fail(text, f"unknown fault {name!r}")
    kind = KINDS[name]
    start_text, plus, dur_text = when.partition("+")
    try:
        start = float(start_text)
        duration = float(dur_text) if plus else kind.duration_s
    except ValueError:
        raise _fail(text, "START and DURATION must be numbers of seconds") from None
    if not (math.isfinite(start) and start >= 0):
        raise _fail(text, f"START {start_text!r} must be a finite number of seconds >= 0")
    if plus and not (duration > 0 or (name == "processing-spike" and duration == 0)):
        raise _fail(text, f"DURATION {dur_text!r} must be > 0 s (or omitted)")
    if math.isnan(duration):
        raise _fail(text, "DURATION must be a number of seconds")
    param: str | float | None = kind.param
    if param_text:
        if kind.param is None:
            raise _fail(text, f"{name} takes no PARAM")
        if isinstance(kind.param, float):
            lo, hi = NUMERIC[name]
            try:
                param = float(param_text)
            except ValueError:
                param = math.nan
            if not lo <= param <= hi:
                raise _fail(text, f"PARAM of {name} is the {kind.param_doc}, {lo:g}..{hi:g}")
        else:
            param = param_text
    return Fault(name, param, start, duration, text)


def parse_faults(specs) -> tuple[Fault, ...]:
    return tuple(parse_fault(s) for s in specs)


def check_faults(faults: tuple[Fault, ...], cameras: list[str], markers: tuple[str, ...]) -> None:
    """The cameras and LEDs the faults name must be the rig's and the layout's."""
    for f in faults:
        if f.name in ("camera-dark", "camera-bumped", "frame-drop") and f.param not in cameras:
            raise ConfigError(f"--fault {f.spec!r}: no camera {f.param!r} in the rig"
                              f" ({', '.join(cameras)})")
        if f.name == "led-dead" and f.param not in markers:
            raise ConfigError(f"--fault {f.spec!r}: no LED {f.param!r} on the wing (one of"
                              f" {', '.join(markers)})")
        if f.name == "cameras-dark" and int(f.param) != f.param:
            raise ConfigError(f"--fault {f.spec!r}: PARAM is the number of cameras kept")


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


class FaultSchedule:
    """The faults of one run, queried by each stage at its own time. Seeded: every draw is a
    function of (seed, fault index, frame set or link tick)."""

    def __init__(self, faults, seed: int = 0):
        self.faults = tuple(parse_fault(f) if isinstance(f, str) else f for f in faults)
        self.seed = int(seed)
        self._spiked: set[int] = set()  # processing spikes already spent (fault indices)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def _of(self, *names: str):
        return [(i, f) for i, f in enumerate(self.faults) if f.name in names]

    def has(self, name: str) -> bool:
        """True when a fault of this kind is in the run."""
        return bool(self._of(name))

    def _rng(self, index: int, *key: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, _STREAM, index, *key])

    # -- camera
    def dark_cameras(self, frame: int, t_s: float, cameras: list[str]) -> set[str]:
        """Cameras that deliver no image of this frame (dark or dropped)."""
        out = set()
        for i, f in self._of("camera-dark", "cameras-dark", "frame-drop"):
            if not f.active(t_s):
                continue
            if f.name == "camera-dark":
                out.add(str(f.param))
            elif f.name == "cameras-dark":
                keep = self._rng(i).permutation(len(cameras))[: int(f.param)]
                out |= {c for k, c in enumerate(cameras) if k not in keep}
            elif self._rng(i, frame).random() < FRAME_DROP_SHARE:
                out.add(str(f.param))
        return out

    def hidden_leds(self, frame: int, t_s: float, markers: tuple[str, ...]) -> np.ndarray:
        """(n_leds,) bool: LEDs that send no light to any camera in this frame set."""
        hidden = np.zeros(len(markers), bool)
        for i, f in self._of("led-dead", "occlusion"):
            if not f.active(t_s):
                continue
            if f.name == "led-dead":
                hidden[markers.index(str(f.param))] = True
            else:
                k = int(round(float(f.param) * len(markers)))
                hidden[self._rng(i, frame).choice(len(markers), k, replace=False)] = True
        return hidden

    def bumped(self, t_s: float) -> dict[str, tuple[np.ndarray, float]]:
        """{camera: (unit axis in the camera frame (3,), angle deg)} of the bumped cameras."""
        return {str(f.param): (_unit_vector(self._rng(i)), BUMP_DEG)
                for i, f in self._of("camera-bumped") if f.active(t_s)}

    def bump_faults(self) -> list[Fault]:
        return [f for _, f in self._of("camera-bumped")]

    def ghosts(self, frame: int, t_s: float) -> list[tuple[int, np.random.Generator]]:
        """[(reflections per camera, generator of this frame's draws)] of the active ghosts."""
        return [(int(f.param), self._rng(i, frame)) for i, f in self._of("ghosts")
                if f.active(t_s)]

    # -- host
    def processing_spike_s(self, t_s: float) -> float | None:
        """The processing time [s] of the first frame set measured at or after a spike's START
        (once per spike), else None."""
        for i, f in self._of("processing-spike"):
            if i not in self._spiked and t_s >= f.start_s:
                self._spiked.add(i)
                return float(f.param) / 1e3
        return None

    # -- link and controller input
    def packet_lost(self, tick: int, t_s: float) -> bool:
        for i, f in self._of("link-loss", "link-burst"):
            if f.active(t_s) and (f.name == "link-burst"
                                  or self._rng(i, tick).random() < float(f.param)):
                return True
        return False

    def measurement_nan(self, t_s: float) -> bool:
        return any(f.active(t_s) for _, f in self._of("measurement-nan"))
