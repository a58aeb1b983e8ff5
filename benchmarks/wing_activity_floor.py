"""The whole wing's command activity floor: what an ideal command would move on each reference,
and the least any command can move while meeting the 80 % goal.

    .venv/bin/python benchmarks/wing_activity_floor.py [--seeds 100,101,102]
        [--cells step/gust,twist/gust,step/calm] [--max-solves 80] [--json FILE]

Model sensor, strong-skin plant, the scenario of irtrack-run --whole-wing; run and set-up
seeds ``--seeds``: use seeds >= 100, which neither the table nor the tests use.

1. Exact paths (every shape, with the gust): the linkage path that cancels the error exactly
   through the identified static map (z = K u + c, wing.identify, measured through the
   sensor): u = K^-1 (r - c) for the reference r alone (FF's command) and u = K^-1 (r - c -
   load) with the gust's load as well; each also through a perfect inverse of the plant's true
   play (the servo at the linkage plus half the play on the side of the linkage's motion).

2. The floor at the goal (``--cells``): the least total variation any linkage path u (T, 12)
   on the 60 Hz samples of the steady window can have while its error e = K u + c + load - r
   keeps the table's RMS, as measured through the sensor's 0.05 mm noise (mean over the
   stations of sqrt(mean e^2 + 0.05^2)), within 20 % of FF's measured RMS on the same run
   (the goal's 80 %): a second-order cone program (least_tv_path). Its optimum is a floor for
   the linkage, the play's crossings left free (lower bound: no command through the play moves
   less). Through a perfect play inverse each reversal of the linkage costs one play width
   more; play_aware_path searches the optimum's direction patterns for one that reverses less
   (an achievable path under the idealisations: an upper bound on the floor through the play).
   Printed as x FF's total variation on the same run, with the error the play-aware path
   leaves in bands (below 1 Hz, 1-5 Hz, above 5 Hz) beside the gust load's own.

Idealisations of both: the static map identified (no servo lag, no flap mode, the plant's
cubic stiffening only as the fit absorbs it), the gust's load known in advance, a perfect play
inverse, the error on the 60 Hz samples. A floor for any law, not a command a servo could
follow. Total variation: deg/s, mean over the servos, the steady window (controller.metrics
command_rates). ``--json FILE`` writes the figures (an old FILE kept as FILE.bak).
"""

from __future__ import annotations

import argparse

import numpy as np
from wing_args import add_seeds
from wing_gust_budget import bands

from controller.metrics import command_rates
from irtrack.cli.plumbing import needs_extra
from irtrack.closedloop.wing import case
from irtrack.closedloop.wing.case import GUST_SEED_OFFSET
from irtrack.closedloop.wing.identify import wing_identification
from irtrack.closedloop.wing.scenario import SHAPES, WingGust, WingScenario
from irtrack.io.files import write_json
from irtrack.records.file_safety import check_output
from synthetic_data.plant import STRONG_SKIN_TOML, PlantParams

DT_S = 1.0 / 60.0  # the link's sample
PATHS = ("ff", "ff through the play", "gust cancelled", "gust cancelled through the play")
GOAL_KEEP = 0.2  # the goal's 80 % over FF: the error RMS kept within 0.2 of FF's
NOISE_MM = 0.05  # the model sensor's noise (closedloop.sim.loop.ModelSensor)
MOVE_TOL_DEG = 1e-3  # moves of a solved path below this are the solver's rounding: none
BUDGET_RTOL = 1e-3  # a solved path may miss the RMS budget by this fraction (the solver's)
CELLS = ("step/gust", "twist/gust", "step/calm")


def through_play(u_link: np.ndarray, width_deg: np.ndarray) -> np.ndarray:
    """The servo command (T, m) deg that puts the linkage on u_link (T, m) through a play of
    width_deg (m,): the linkage plus half the play on the side it moves to (kept while it
    stands still)."""
    du = np.diff(u_link, axis=0)
    side = np.zeros_like(u_link)
    cur = np.sign(du[0])
    for i in range(len(u_link)):
        if i:
            cur = np.where(du[i - 1] != 0.0, np.sign(du[i - 1]), cur)
        side[i] = cur
    return u_link + 0.5 * side * width_deg


def steady_inputs(scenario: WingScenario) -> tuple[np.ndarray, np.ndarray]:
    """The reference and the gust's load (T, 12) mm on the steady window's 60 Hz samples."""
    t = np.arange(0.0, scenario.total_s, DT_S)
    t = t[t >= scenario.settle_s]
    gust = WingGust(scenario, scenario.seed + GUST_SEED_OFFSET)
    return scenario.reference(t), np.array([gust.load_mm(x) for x in t])


def floors(scenario: WingScenario, params: PlantParams) -> dict:
    """Total variation (deg/s) of the four exact paths (PATHS) of one scenario."""
    ident = wing_identification(scenario, params)
    k_inv = np.linalg.inv(ident.static_gain_mm_per_deg)
    ref, load = steady_inputs(scenario)
    u_ff = (ref - ident.offset_mm) @ k_inv.T
    u_gust = (ref - ident.offset_mm - load) @ k_inv.T
    width = params.backlash_per_servo_deg()
    paths = (u_ff, through_play(u_ff, width), u_gust, through_play(u_gust, width))
    return {name: float(np.mean(command_rates(u, DT_S)[0]))
            for name, u in zip(PATHS, paths, strict=True)}


def measured_rms(err_mm: np.ndarray, noise_mm: float) -> float:
    """The table's RMS of an error (T, n) mm measured through noise_mm of sensor noise: the
    mean over the stations of sqrt(mean_t e^2 + noise^2)."""
    return float(np.mean(np.sqrt(np.mean(err_mm**2, axis=0) + noise_mm**2)))


def least_tv_path(gain: np.ndarray, free_mm: np.ndarray, noise_mm: float, budget_mm: float,
                  pattern: np.ndarray | None = None) -> np.ndarray | None:
    """The linkage path u (T, m) deg of least total variation whose error e = u K^T + free
    (gain K (n, m) mm/deg; free_mm (T, n): the error at u = 0) keeps measured_rms(e,
    noise_mm) <= budget_mm; pattern (T-1, m) of +1 / -1: the one direction each move may take
    (None: either). A second-order cone program (cvxpy, Clarabel); None when infeasible or
    when the solver's path (moves under MOVE_TOL_DEG removed) misses the budget by more than
    BUDGET_RTOL."""
    import cvxpy as cp  # the bench extra, checked by main

    n_t, n = free_mm.shape
    u = cp.Variable((n_t, gain.shape[1]))
    err = u @ gain.T + free_mm
    noise = np.array([noise_mm])
    station_rms = cp.hstack([cp.norm(cp.hstack([err[:, i] / np.sqrt(n_t), noise]))
                             for i in range(n)])
    du = cp.diff(u, axis=0)
    cons = [cp.sum(station_rms) <= budget_mm * n]
    if pattern is not None:
        cons.append(cp.multiply(du, pattern) >= 0)
    prob = cp.Problem(cp.Minimize(cp.sum(cp.abs(du))), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:  # numerically hopeless (an infeasible pattern, mostly)
        return None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None
    path = snap(u.value)
    if measured_rms(path @ gain.T + free_mm, noise_mm) > budget_mm * (1.0 + BUDGET_RTOL):
        return None  # an inaccurate solution that misses the budget
    return path


def snap(u: np.ndarray, tol_deg: float = MOVE_TOL_DEG) -> np.ndarray:
    """u (T, m) with every move smaller than tol_deg removed (the path holds instead)."""
    out = u.copy()
    for k in range(1, len(out)):
        out[k] = np.where(np.abs(u[k] - out[k - 1]) < tol_deg, out[k - 1], u[k])
    return out


def direction_pattern(u: np.ndarray) -> np.ndarray:
    """(T-1, m) the direction of each move of u (T, m), +1 / -1; a hold takes the last move's
    direction (the first move's before it; +1 for a path that never moves)."""
    s = np.sign(np.diff(u, axis=0))
    out = np.ones_like(s)
    for j in range(s.shape[1]):
        moves = np.flatnonzero(s[:, j])
        cur = s[moves[0], j] if moves.size else 1.0
        for k in range(len(s)):
            cur = s[k, j] if s[k, j] else cur
            out[k, j] = cur
    return out


def runs(pattern: np.ndarray) -> list[tuple[int, int, int]]:
    """(servo, start, stop) of each run of one direction in pattern (T-1, m), stop exclusive."""
    out = []
    for j in range(pattern.shape[1]):
        bounds = np.concatenate([[0], np.flatnonzero(np.diff(pattern[:, j])) + 1,
                                 [len(pattern)]])
        out += [(j, int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return out


def through_play_tv(u: np.ndarray, width_deg: np.ndarray, dt_s: float = DT_S) -> float:
    """Total variation (deg/s, mean over the servos) of u (T, m) through a perfect inverse of
    a play of width_deg (m,): the linkage's own plus one play width at each reversal."""
    return float(np.mean(command_rates(through_play(u, width_deg), dt_s)[0]))


def play_aware_path(gain, free_mm, noise_mm, budget_mm, width_deg, max_solves: int = 80):
    """The least-total-variation path (least_tv_path) and one that crosses the play less: in
    the best path's direction pattern, each run of one direction (least motion first) is
    turned to its neighbours' direction, which removes its reversals, and the path under that
    pattern is kept when it still meets the budget at less total variation through the play
    (through_play_tv); until no run gains or max_solves programs are solved. Returns (the free
    path, the play-aware path, programs solved); (None, None, 1) when even the free path
    cannot meet the budget."""
    free = least_tv_path(gain, free_mm, noise_mm, budget_mm)
    if free is None:
        return None, None, 1
    best, cost, solves, tried = free, through_play_tv(free, width_deg), 1, set()
    while solves < max_solves:
        pattern = direction_pattern(best)
        moved = np.abs(np.diff(best, axis=0))
        cands = [r for r in runs(pattern) if (r, pattern[r[1], r[0]]) not in tried
                 and r[2] - r[1] < len(pattern)]
        cands.sort(key=lambda r: moved[r[1]:r[2], r[0]].sum())
        gained = False
        for j, a, b in cands[:max_solves - solves]:
            tried.add(((j, a, b), pattern[a, j]))
            trial = pattern.copy()
            trial[a:b, j] = -pattern[a, j]
            u = least_tv_path(gain, free_mm, noise_mm, budget_mm, trial)
            solves += 1
            if u is not None and (c := through_play_tv(u, width_deg)) < cost - 1e-6:
                best, cost, gained = u, c, True
                break
        if not gained:
            break
    return free, best, solves


def goal_floor(scenario: WingScenario, params: PlantParams, max_solves: int) -> dict:
    """The floor at the goal of one scenario (module docstring, 2): FF's measured RMS and
    total variation on the run, the linkage floor, its optimum through the play, the
    play-aware path through the play (deg/s and x FF), and the error bands (mm) the
    play-aware path leaves beside the gust load's."""
    ident = wing_identification(scenario, params)
    ff, _ = case.run_wing_case(scenario, params, ident, "ff")
    ref, load = steady_inputs(scenario)
    gain, free_mm = ident.static_gain_mm_per_deg, ident.offset_mm + load - ref
    budget = GOAL_KEEP * ff.rms_mm
    width = params.backlash_per_servo_deg()
    free, best, solves = play_aware_path(gain, free_mm, NOISE_MM, budget, width, max_solves)
    out = {"ff_rms_mm": ff.rms_mm, "budget_mm": budget,
           "ff_total_variation_deg_s": ff.total_variation_deg_s, "programs": solves}
    if free is None:
        return {**out, "feasible": False}
    figures = {"linkage_floor": float(np.mean(command_rates(free, DT_S)[0])),
               "floor_through_play": through_play_tv(free, width),
               "play_aware_through_play": through_play_tv(best, width)}
    err = best @ gain.T + free_mm
    return {**out, "feasible": True, **{f"{k}_deg_s": v for k, v in figures.items()},
            **{f"{k}_x_ff": v / ff.total_variation_deg_s for k, v in figures.items()},
            "play_aware_reversals_per_s": float(np.mean(command_rates(best, DT_S)[1])),
            "play_aware_rms_mm": measured_rms(err, NOISE_MM),
            "play_aware_error_bands_mm": bands(err, 1.0 / DT_S),
            "load_bands_mm": bands(load, 1.0 / DT_S)}


def _cell(name: str) -> tuple[str, bool]:
    shape, _, kind = name.partition("/")
    if shape not in SHAPES or kind not in ("gust", "calm"):
        raise ValueError(name)
    return shape, kind == "gust"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_seeds(p, "100,101,102")
    p.add_argument("--cells", default=",".join(CELLS),
                   help="comma-separated SHAPE/gust or SHAPE/calm cells for the floor at the"
                   " goal ('' for none)")
    p.add_argument("--max-solves", type=int, default=80,
                   help="programs the play-aware search may solve per run (>= 1)")
    p.add_argument("--json", help="write the figures to this JSON file")
    args = p.parse_args(argv)
    seeds = args.seeds
    if args.cells and (missing := needs_extra(p.prog, "bench", "cvxpy")):
        return missing
    try:
        cells = [_cell(c) for c in args.cells.split(",") if c]
    except ValueError as exc:
        p.error(f"--cells: expected SHAPE/gust or SHAPE/calm with SHAPE one of"
                f" {', '.join(SHAPES)}, found {exc}")
    if args.max_solves < 1:
        p.error(f"--max-solves: expected an integer >= 1, found {args.max_solves}")
    if args.json:
        check_output(args.json, "--json")
    params = PlantParams.from_toml(STRONG_SKIN_TOML)
    base = WingScenario(sensor="model", disturbed=True)
    out = {"seeds": seeds, "shapes": {}, "goal": {}}
    print("Exact paths, with the gust")
    print(f"{'shape':8s}" + "".join(f" {name:>32s}" for name in PATHS) + "  [deg/s (x FF)]")
    for shape in SHAPES:
        runs_ = [floors(base.with_(shape=shape, seed=s, setup_seed=s), params) for s in seeds]
        mean = {k: float(np.mean([r[k] for r in runs_])) for k in PATHS}
        out["shapes"][shape] = mean
        print(f"{shape:8s}" + "".join(
            f" {mean[k]:24.1f} ({mean[k] / mean['ff']:4.1f} x)" for k in PATHS), flush=True)
    if cells:
        print("\nThe floor at the goal (RMS <= 20 % of FF's), total variation deg/s (x FF)")
        print(f"{'cell':11s} {'seed':>4s} {'FF':>5s} {'linkage floor':>14s}"
              f" {'its path thru play':>19s} {'play-aware thru play':>21s} {'rev/s':>5s}"
              f"  error left < 1 / 1-5 / > 5 Hz (load's) mm")
    for shape, disturbed in cells:
        name = f"{shape}/{'gust' if disturbed else 'calm'}"
        rows = {}
        for s in seeds:
            r = goal_floor(base.with_(shape=shape, disturbed=disturbed, seed=s, setup_seed=s),
                           params, args.max_solves)
            rows[s] = r
            if not r["feasible"]:
                print(f"{name:11s} {s:4d} no path meets the budget", flush=True)
                continue
            eb, lb = r["play_aware_error_bands_mm"], r["load_bands_mm"]
            print(f"{name:11s} {s:4d} {r['ff_total_variation_deg_s']:5.2f}"
                  + "".join(f" {r[f'{k}_deg_s']:7.2f} ({r[f'{k}_x_ff']:4.2f}x)" for k in (
                      "linkage_floor", "floor_through_play", "play_aware_through_play"))
                  + f" {r['play_aware_reversals_per_s']:5.2f}  " + " / ".join(
                      f"{eb[b]:.3f} ({lb[b]:.3f})" for b in ("below_1hz", "1_5hz", "above_5hz")),
                  flush=True)
        ok = [r for r in rows.values() if r["feasible"]]
        if ok:
            print(f"{name:11s} mean " + " ".join(
                f"{k} {np.mean([r[f'{k}_x_ff'] for r in ok]):.2f}x" for k in (
                    "linkage_floor", "floor_through_play", "play_aware_through_play")))
        out["goal"][name] = {str(s): r for s, r in rows.items()}
    if args.json:
        write_json(args.json, out, "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
