"""The morphing-module plant: six TRIC modules, two servos each, 12 trailing-edge stations.

Per servo i (station i, module i // 2), integrated at a fine step h (default 1/1500 s):

    servo:      a_dd = wn^2 db(u_i - a) - 2 zeta wn a_d,  |a_d| <= rate,  |a| <= limit
                (db = deadband; semi-implicit Euler)
    backlash:   b = play(a, width)                        (play operator, Sun et al. 2022 Sec. I)
    kinematics: s = K_module (b + k3 b^3 / limit^2)       (2x2 per module, off-diagonal coupling)
    skin:       c = C s                                   (neighbouring modules through the skin)
    flap mode:  z_dd = wf^2 (c + w - z) - 2 zeta_f wf z_d

w (12,) mm is an external load on the trailing edge (e.g. a gust), as the static displacement
it would cause (``MorphingPlant.load_mm``, held over each ``advance``; zero by default).

Commands u (12,) deg, displacements z (12,) mm positive up in F_B, time in s. Parameters come
from synthetic_data/plant.toml (documented defaults); ``PlantParams.from_toml`` rejects unknown
keys.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numba
import numpy as np

from irtrack.records.errors import ConfigError
from irtrack.records.file_safety import load_toml
from irtrack.records.values import is_number

MAX_RATE_HZ = 100_000.0
PLANT_FIX = "correct the plant file (layout: synthetic_data/plant.toml)"
N_MODULES = 6
N_STATIONS = 12
DEFAULT_TOML = Path(__file__).with_name("plant.toml")
# the default plant with a stiffer skin between the modules (the whole wing's, issue 25)
STRONG_SKIN_TOML = Path(__file__).with_name("plant_strong_skin.toml")
# the largest magnitude of each parameter: far beyond a real wing, short of overflowing the
# integration (a play of 1e308 deg would run as inf)
MAX_ABS = {"servo_natural_frequency_hz": 1000.0, "servo_damping": 100.0,
           "servo_rate_limit_deg_s": 1e5, "servo_limit_deg": 180.0, "servo_deadband_deg": 180.0,
           "backlash_width_deg": 360.0, "backlash_widths_deg": 360.0, "gain_mm_per_deg": 100.0,
           "coupling": 100.0, "stiffening": 100.0, "mode_frequency_hz": 10_000.0,
           "mode_damping": 100.0, "neighbour_coupling": 100.0, "neighbour_coupling_far": 100.0}

_SECTIONS = {
    "servo": {
        "natural_frequency_hz": "servo_natural_frequency_hz",
        "damping": "servo_damping",
        "rate_limit_deg_s": "servo_rate_limit_deg_s",
        "limit_deg": "servo_limit_deg",
        "deadband_deg": "servo_deadband_deg",
    },
    "backlash": {"width_deg": "backlash_width_deg", "widths_deg": "backlash_widths_deg"},
    "kinematics": {
        "gain_mm_per_deg": "gain_mm_per_deg",
        "coupling": "coupling",
        "stiffening": "stiffening",
    },
    "skin": {
        "mode_frequency_hz": "mode_frequency_hz",
        "mode_damping": "mode_damping",
        "neighbour_coupling": "neighbour_coupling",
        "neighbour_coupling_far": "neighbour_coupling_far",
    },
    "integration": {"rate_hz": "rate_hz"},
}


@dataclass(frozen=True)
class PlantParams:
    """Plant parameters (units in the names). Defaults = synthetic_data/plant.toml."""

    servo_natural_frequency_hz: float = 6.0
    servo_damping: float = 0.7
    servo_rate_limit_deg_s: float = 400.0
    servo_limit_deg: float = 30.0
    servo_deadband_deg: float = 0.2
    backlash_width_deg: float = 6.0
    # per-servo play (12,) deg overriding backlash_width_deg; () = every servo has that width
    backlash_widths_deg: tuple[float, ...] = ()
    gain_mm_per_deg: float = 0.2
    coupling: float = 0.2
    stiffening: float = 0.15
    mode_frequency_hz: float = 12.0
    mode_damping: float = 0.15
    neighbour_coupling: float = 0.15
    neighbour_coupling_far: float = 0.05
    rate_hz: float = 1500.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "backlash_widths_deg":
                if not all(is_number(w) and np.isfinite(w) for w in value):
                    raise ConfigError(f"plant backlash_widths_deg must be finite numbers, found"
                                      f" {value!r}")
            elif not (is_number(value) and np.isfinite(value)):
                raise ConfigError(f"plant {f.name} must be a finite number, found {value!r}")
            if f.name in MAX_ABS and np.any(np.abs(value) > MAX_ABS[f.name]):
                raise ConfigError(f"plant {f.name} must be within +-{MAX_ABS[f.name]:g}, found"
                                  f" {value!r:.60}")
        positive = ("servo_natural_frequency_hz", "servo_damping", "servo_rate_limit_deg_s",
                    "servo_limit_deg", "gain_mm_per_deg", "mode_frequency_hz", "mode_damping")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"plant {name} must be > 0, found {getattr(self, name)}")
        for name in ("servo_deadband_deg", "backlash_width_deg", "stiffening"):
            if getattr(self, name) < 0:
                raise ConfigError(f"plant {name} must be >= 0, found {getattr(self, name)}")
        widths = self.backlash_widths_deg
        if widths and (len(widths) != N_STATIONS or not all(w >= 0 for w in widths)):
            raise ConfigError(f"plant backlash_widths_deg must be {N_STATIONS} widths >= 0 (one"
                              f" per servo) or empty, found {widths!r}")
        if not 1000.0 <= self.rate_hz <= MAX_RATE_HZ:
            raise ConfigError(
                f"plant rate_hz must be 1000 (fine integration) to {MAX_RATE_HZ:g} (beyond, a"
                f" run only takes longer), found {self.rate_hz}"
            )
        wn = 2 * np.pi * max(self.servo_natural_frequency_hz, self.mode_frequency_hz)
        if wn / self.rate_hz > 0.3:
            raise ConfigError(
                f"plant rate_hz {self.rate_hz} too low for a {wn / 2 / np.pi:.1f} Hz mode; "
                f"use >= {wn / 0.3:.0f}"
            )

    @classmethod
    def from_toml(cls, path: str | Path = DEFAULT_TOML, **overrides: float) -> PlantParams:
        """Read a plant TOML (sections of plant.toml); unknown sections or keys raise
        ConfigError naming them. ``overrides`` replace fields by their dataclass name."""
        doc = load_toml(path, "plant file", ConfigError,
                        fix="pass an existing plant TOML (layout: synthetic_data/plant.toml)")
        return cls.from_dict(doc, source=str(path), **overrides)

    @classmethod
    def from_dict(cls, doc: dict, source: str = "plant", **overrides: float) -> PlantParams:
        values: dict[str, float] = {}
        for section, table in doc.items():
            if section not in _SECTIONS:
                raise ConfigError(
                    f"{source}: unknown section [{section}]; expected one of {sorted(_SECTIONS)}:"
                    f" {PLANT_FIX}")
            if not isinstance(table, dict):
                raise ConfigError(f"{source}: [{section}] must be a table, found {table!r};"
                                  f" {PLANT_FIX}")
            for key, value in table.items():
                if key not in _SECTIONS[section]:
                    raise ConfigError(
                        f"{source}: unknown key '{key}' in [{section}]; expected one of "
                        f"{sorted(_SECTIONS[section])}: {PLANT_FIX}")
                if key == "widths_deg":
                    if not isinstance(value, list) or not all(
                            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
                        raise ConfigError(f"{source}: [backlash] widths_deg must be a list of "
                                          f"{N_STATIONS} numbers (deg), found {value!r};"
                                          f" {PLANT_FIX}")
                    values["backlash_widths_deg"] = tuple(float(v) for v in value)
                    continue
                if not isinstance(value, int | float) or isinstance(value, bool):
                    raise ConfigError(f"{source}: [{section}] {key} must be a number, "
                                      f"found {value!r}; {PLANT_FIX}")
                values[_SECTIONS[section][key]] = float(value)
        names = {f.name for f in fields(cls)}
        for key in overrides:
            if key not in names:
                raise ConfigError(f"unknown plant parameter '{key}'; expected one of "
                                  f"{sorted(names)}")
        values.update({k: tuple(map(float, v)) if k == "backlash_widths_deg" else float(v)
                       for k, v in overrides.items()})
        try:
            return cls(**values)
        except ConfigError as exc:
            keys = [f"[{section}] {key}" for section, table in _SECTIONS.items()
                    for key, name in table.items() if f"plant {name} " in str(exc)]
            raise ConfigError(f"{source}: {exc}" + (f" (the file's {keys[0]})" if keys else "")
                              + f"; {PLANT_FIX}") from None

    @property
    def step_s(self) -> float:
        return 1.0 / self.rate_hz

    def backlash_per_servo_deg(self) -> np.ndarray:
        """(12,) play width of each servo, deg."""
        if self.backlash_widths_deg:
            return np.asarray(self.backlash_widths_deg, dtype=float)
        return np.full(N_STATIONS, self.backlash_width_deg)


def kinematic_matrix(params: PlantParams) -> np.ndarray:
    """(12, 12) map from the (stiffened) effective servo angles (deg) to the trailing-edge
    displacements (mm): block-diagonal TRIC maps, then the skin coupling to neighbours."""
    g, c = params.gain_mm_per_deg, params.coupling
    k = np.zeros((N_STATIONS, N_STATIONS))
    for j in range(N_MODULES):
        i = 2 * j
        k[i : i + 2, i : i + 2] = g * np.array([[1.0, c], [c, 1.0]])
    skin = np.eye(N_STATIONS)
    near, far = params.neighbour_coupling, params.neighbour_coupling_far
    for i in range(N_STATIONS):
        if i % 2 == 0 and i >= 2:  # first station of a module: previous module
            skin[i, i - 1], skin[i, i - 2] = near, far
        if i % 2 == 1 and i <= N_STATIONS - 3:  # second station: next module
            skin[i, i + 1], skin[i, i + 2] = near, far
    return skin @ k


@numba.njit(cache=True)
def _integrate(state, u, n_steps, h, k_a, c_a, k_f, c_f, deadband, rate, lim, half, stiff, m,
               load, out):
    """Fine-step integration of the twelve stations (semi-implicit Euler), compiled.

    state (5, 12) = servo angle [deg], rate [deg/s], backlash output [deg], z [mm],
    z rate [mm/s], updated in place; u (12,) commands [deg] held; half (12,) half play width
    per servo [deg]; m (12, 12) kinematic matrix [mm/deg]; load (12,) external load as a
    displacement [mm]; out (n_steps, 12) receives z after each step (or has 0 rows).
    Per station and step:
        e  = deadband(u - a)                           servo error [deg]
        ad = clip(ad + h (k_a e - c_a ad), +-rate)     rate-limited 2nd-order servo
        a  = clip(a + h ad, +-lim)                     (rate 0 at the end stops)
        b  = clip(b, a - half, a + half)               play operator (backlash)
        c  = m (b + stiff b^3)                         TRIC kinematics + skin coupling
        zd = zd + h (k_f (c + load - z) - c_f zd);  z = z + h zd    lightly damped flap mode
    """
    n = u.shape[0]
    a, ad, b, z, zd = state[0], state[1], state[2], state[3], state[4]
    c = np.empty(n)
    for s in range(n_steps):
        for i in range(n):
            e = u[i] - a[i]
            e = max(e - deadband, 0.0) if e > 0 else min(e + deadband, 0.0)
            r = ad[i] + h * (k_a * e - c_a * ad[i])
            ad[i] = min(max(r, -rate), rate)
            a[i] += h * ad[i]
            if a[i] > lim or a[i] < -lim:
                a[i] = min(max(a[i], -lim), lim)
                ad[i] = 0.0
            b[i] = min(max(b[i], a[i] - half[i]), a[i] + half[i])
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += m[i, j] * (b[j] + stiff * b[j] ** 3)
            c[i] = acc + load[i]
        for i in range(n):
            zd[i] += h * (k_f * (c[i] - z[i]) - c_f * zd[i])
            z[i] += h * zd[i]
        if out.shape[0]:
            out[s] = z


class MorphingPlant:
    """Stateful plant; ``advance(u_cmd_deg, n_steps)`` integrates n fine steps with u held.

    State arrays (12,): servo angle_deg and rate_deg_s, backlash output_deg, z_mm and z_rate;
    load_mm (12,): the external load on the trailing edge, mm (see the module docstring).
    """

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = p = params or PlantParams()
        self.h = p.step_s
        self.wn = 2 * np.pi * p.servo_natural_frequency_hz
        self.wf = 2 * np.pi * p.mode_frequency_hz
        self.matrix = kinematic_matrix(p)
        self.half_play_deg = 0.5 * p.backlash_per_servo_deg()
        self.reset()

    def reset(self) -> None:
        z = np.zeros(N_STATIONS)
        self.angle_deg = z.copy()
        self.rate_deg_s = z.copy()
        self.backlash_deg = z.copy()
        self.z_mm = z.copy()
        self.z_rate_mm_s = z.copy()
        self.t_s = 0.0
        self.load_mm = z.copy()

    def advance(self, u_cmd_deg: np.ndarray, n_steps: int, out: np.ndarray | None = None):
        """Integrate n_steps fine steps with the commands u (12,) deg held (ZOH).

        If ``out`` (n_steps, 12) is given, z_mm after each step is written into it.
        Returns z_mm (12,) after the last step.
        """
        p = self.params
        u = np.clip(np.asarray(u_cmd_deg, dtype=float), -p.servo_limit_deg, p.servo_limit_deg)
        if u.shape != (N_STATIONS,):
            raise ConfigError(f"u_cmd_deg must have shape (12,), found {u.shape}")
        h, wn, wf = self.h, self.wn, self.wf
        out_buf = np.empty((n_steps if out is not None else 0, N_STATIONS))
        state = np.stack([self.angle_deg, self.rate_deg_s, self.backlash_deg, self.z_mm,
                          self.z_rate_mm_s])
        _integrate(state, u, int(n_steps), h, wn * wn, 2 * p.servo_damping * wn, wf * wf,
                   2 * p.mode_damping * wf, p.servo_deadband_deg, p.servo_rate_limit_deg_s,
                   p.servo_limit_deg, self.half_play_deg,
                   p.stiffening / p.servo_limit_deg**2, self.matrix,
                   np.asarray(self.load_mm, dtype=float), out_buf)
        if out is not None:
            out[:n_steps] = out_buf
        self.angle_deg, self.rate_deg_s, self.backlash_deg, self.z_mm, self.z_rate_mm_s = (
            state.copy())
        z = self.z_mm
        self.t_s += n_steps * h
        return z.copy()


def static_sweep(
    params: PlantParams | None = None, stations: tuple[int, int] = (2, 3),
    angles_deg: np.ndarray | None = None, settle_s: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Static sweep of one module, as the FF baseline was identified (Sun et al. 2022).

    The two servos of ``stations`` (0-based; (2, 3) = module 2, channels 3 and 4) visit every
    pair of ``angles_deg`` (default -20..20 deg in 10 deg steps: 25 points, unequal commands
    included) in raster order and then in reverse order, so that each point is approached from
    both sides of the backlash, settling ``settle_s`` at each. Returns u_deg (2n, 2), z_mm (2n, 2)
    (the steady displacements of the same two stations).
    """
    plant = MorphingPlant(params)
    angles = np.linspace(-20.0, 20.0, 5) if angles_deg is None else np.asarray(angles_deg)
    n_settle = int(round(settle_s / plant.h))
    u_all, z_all = [], []
    i, j = stations
    grid = [(a, b) for a in angles for b in angles]
    for a, b in grid + grid[::-1]:
        u = np.zeros(N_STATIONS)
        u[i], u[j] = a, b
        z = plant.advance(u, n_settle)
        u_all.append([a, b])
        z_all.append([z[i], z[j]])
    return np.array(u_all), np.array(z_all)


def hysteresis_sweep(
    params: PlantParams | None = None, stations: tuple[int, int] = (2, 3),
    angles_deg: np.ndarray | None = None, settle_s: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Both servos of a module stepped together up (-20 .. 20 deg) then down again.

    Returns u_up (n, 2), z_up (n, 2), u_down (n, 2), z_down (n, 2) (down in the same order as
    up), deg and mm: the two branches of the static hysteresis loop.
    """
    plant = MorphingPlant(params)
    angles = np.linspace(-20.0, 20.0, 9) if angles_deg is None else np.asarray(angles_deg)
    n_settle = int(round(settle_s / plant.h))
    i, j = stations
    branches = []
    for seq in (angles, angles[::-1]):
        zs = []
        for a in seq:
            u = np.zeros(N_STATIONS)
            u[i] = u[j] = a
            z = plant.advance(u, n_settle)
            zs.append([z[i], z[j]])
        branches.append(np.array(zs))
    u2 = np.column_stack([angles, angles])
    return u2, branches[0], u2, branches[1][::-1]
