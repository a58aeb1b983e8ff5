"""The literal eq. (23) at 60 and 500 Hz, with both readings of its derivative term
(``irtrack-run --why-literal``; the ``multirate`` campaign over seeds).

``stability_rows(kp, kd)``: the error dynamics each reading imposes with an exact model
(controller.error_dynamics_roots; SPEC.md section 5) at the link rate (60 Hz) and the paper's
host rate (500 Hz): roots, spectral radius, stable or not. ``variant_rows(omega, seed, ...)``:
the multirate campaign's controllers (FF; imndi-paper at 60 Hz and at 500 Hz with RLS on
every host step or on fresh samples; explicit and implicit kd) on one undisturbed case, with
RMS, W_b, L_b, the improvement over FF (%), the share of saturated commands and the online
model's final |G11| (mm/deg) against the static gain.
"""

from __future__ import annotations

import copy

import numpy as np

from controller import error_dynamics_roots
from irtrack.closedloop.sweep.campaign import Campaign, load_doc
from irtrack.closedloop.sweep.task import run_task

RATES_HZ = (60.0, 500.0)


def stability_rows(kp: float = 22.5, kd: float = 1.5) -> list[dict]:
    """One row per (rate, reading): the roots of the error dynamics and whether they are
    inside the unit circle."""
    rows = []
    for rate in RATES_HZ:
        for form in ("explicit", "implicit"):
            roots = error_dynamics_roots(kp, kd, 1.0 / rate, form)
            radius = float(np.max(np.abs(roots)))
            rows.append({"rate_hz": rate, "kd_form": form, "kp": kp, "kd": kd,
                         "roots": [round(float(r.real), 4) for r in roots],
                         "spectral_radius": radius, "stable": radius < 1.0})
    return rows


def one_case_campaign(omega_rad_s: float, seed: int, sensor: str = "model") -> Campaign:
    """The multirate campaign on one undisturbed case (replicate ``seed``)."""
    doc = copy.deepcopy(load_doc("multirate")[0])
    doc["name"] = "multirate-one-case"
    doc["replicates"], doc["first_replicate"] = 1, int(seed)
    doc["axes"].update(omega_rad_s=[float(omega_rad_s)], disturbed=[False], sensor=[sensor])
    return Campaign.from_doc(doc, "multirate (one case)")


def variant_rows(omega_rad_s: float = 3.0, seed: int = 0, sensor: str = "model") -> list[dict]:
    """The multirate campaign's controllers on one case, FF first (see the module doc)."""
    campaign = one_case_campaign(omega_rad_s, seed, sensor)
    rows = [run_task(campaign, i) for i in range(campaign.n_runs)]
    ff = next(r for r in rows if r["controller"] == "ff")
    out = []
    for r in rows:
        options = campaign.doc.get("controllers", {}).get(r["controller"], {})
        out.append({
            "controller": r["controller"],
            "host_rate_hz": float(options.get("host_rate_hz", 60.0)) if r["factory"] ==
            "imndi-paper" else None,
            "rls_on": options.get("rls_on", "every") if options.get("host_rate_hz") else None,
            "kd_form": options.get("kd_form", "explicit") if r["factory"] == "imndi-paper"
            else None,
            "rms_mm": r["rms_mm"], "W_b_mm": r["W_b_mm"], "L_b_mm": r["L_b_mm"],
            "improvement_pct": 100.0 * (ff["rms_mm"] - r["rms_mm"]) / ff["rms_mm"],
            "saturated_share": r["saturated_share"],
            "g11_final_mm_per_deg": r["g11_final_mm_per_deg"],
            "static_gain_mm_per_deg": r["ident_gain_mm_per_deg"],
            "seed": r["seed"], "omega_rad_s": r["omega_rad_s"],
        })
    return out


def format_report(stability: list[dict], variants: list[dict]) -> str:
    """The two tables as text for the terminal."""
    lines = ["Error dynamics of eq. (23) with an exact model (kp = {kp:g}, kd = {kd:g}):".format(
        **stability[0])]
    for s in stability:
        roots = ", ".join(f"{r:+.3f}" for r in s["roots"])
        lines.append(f"  {s['rate_hz']:5.0f} Hz  {s['kd_form']:8s}  roots {roots:16s}  "
                     f"|z|max {s['spectral_radius']:.3f}  "
                     f"{'stable' if s['stable'] else 'UNSTABLE'}")
    lines += ["  explicit = eq. (21) as printed (-kp dt e - kd de: root product -kd, so kd > 1 "
              "diverges);", "  implicit = de taken at t+1 (-kp dt e / (1 + kd)).", "",
              f"The literal law at 60 and 500 Hz on one case (omega {variants[0]['omega_rad_s']:g}"
              f" rad/s, undisturbed, seed {variants[0]['seed']}):",
              "  controller                 rate   RLS    kd        RMS mm  W_b mm  L_b mm  "
              "vs FF %  saturated  |G11| mm/deg"]
    for v in variants:
        rate = "" if v["host_rate_hz"] is None else f"{v['host_rate_hz']:.0f}"
        lines.append(
            f"  {v['controller']:26s} {rate:>4s}   {v['rls_on'] or '':6s} {v['kd_form'] or '':8s}"
            f"  {v['rms_mm']:6.2f}  {v['W_b_mm']:6.2f}  {v['L_b_mm']:6.2f}  "
            f"{v['improvement_pct']:7.1f}  {100 * v['saturated_share']:7.0f} %  "
            f"{v['g11_final_mm_per_deg']:.4f}")
    lines.append(f"  (static gain {variants[0]['static_gain_mm_per_deg']:.3f} mm/deg; over seeds"
                 ": irtrack-sweep multirate --out m.parquet, then --report m.parquet)")
    return "\n".join(lines)
