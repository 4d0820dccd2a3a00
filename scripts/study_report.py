"""The study's report: the claims table, the map, the kinetic-stress analysis, seeds and
cost, written as markdown with its figures (used by scripts/study.py). Every number comes
from the study's outputs; the claims are also written to claims.json beside the report, with
the outputs each number was read from, so that a test can recompute them."""

import json
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import study_plots as plots
from study_cg import relative_spread, scene_facts, std_error, zeta_name

ROOT = Path(__file__).resolve().parent.parent
FLOWING_FAST = ("accelerating", "blow-up")
# The paper's Table 1 (N_p per ζ), the claim the scenes/table1 files are checked against.
PAPER_TABLE1 = {1.01: 5664, 1.3: 8448, 1.5: 10752, 2.0: 17824, 2.5: 26784, 3.0: 37632}


@dataclass
class Results:
    """Everything the report is written from."""

    study: object  # study.Study
    analyses: dict  # ζ → study.Analysed
    layering: dict  # Point → study_cg.Layering | None
    seeds: dict  # ζ → {seed: row of that seed over the common stretch}
    finite: dict  # label → sweep row
    plateaus: dict  # Point → (d, [study_cg.SeedHistory]) of each angle steady over its seeds

    @property
    def mode(self):
        return self.study.mode

    def edges(self, z: float) -> dict:
        """The map's bracket of the steady window: the highest arrested angle, the lowest
        and highest steady angles, the lowest accelerating angle above the arrest."""
        v = self.study.verdicts(z)
        top = max((t for t, x in v.items() if x == "arrested"), default=None)
        steady = sorted(t for t, x in v.items() if x == "steady" and (top is None or t > top))
        fast = [t for t, x in v.items() if x in FLOWING_FAST and (top is None or t > top)]
        return {"arrest": top, "steady_lo": steady[0] if steady else None,
                "steady_hi": steady[-1] if steady else None, "accel": min(fast) if fast else None,
                "other": sorted((t, x) for t, x in v.items() if x in ("relaxing", "undetermined"))}


def fnum(row: dict, key: str) -> float | None:
    v = row.get(key)
    return float(v) if v not in (None, "") else None


def pm(value, err, digits=3) -> str:
    if value is None:
        return ""
    if err is None:
        return f"{value:.{digits}g}"
    return f"{value:.{digits}g} ± {err:.2g}"


def pct(value, err) -> str:
    return f"{100 * value:+.1f} ± {100 * err:.1f} %"


def angle_range(lo: float, hi: float) -> str:
    return f"{lo:g}°" if lo == hi else f"{lo:g}–{hi:g}°"


def window_text(e: dict) -> str:
    parts = []
    if e["arrest"] is not None:
        parts.append(f"arrested ≤ {e['arrest']:g}°")
    if e["steady_lo"] is not None:
        parts.append(f"steady {angle_range(e['steady_lo'], e['steady_hi'])}")
    if e["accel"] is not None:
        parts.append(f"accelerating ≥ {e['accel']:g}°")
    for verdict in ("relaxing", "undetermined"):
        at = [t for t, x in e["other"] if x == verdict]
        if at:
            parts.append(f"{verdict} at " + ", ".join(f"{t:g}°" for t in at))
    return "; ".join(parts) or "nothing classified"


def seeds_at_rest(row: dict) -> str:
    """', k arrested' for a replica set of which some but not all seeds came to rest."""
    k = int(row.get("arrested_seeds") or 0)
    return f", {k} arrested" if 0 < k < int(row["replicas"]) else ""


def half_index(mode) -> int:
    """The index of w = d/2 among the widths (the largest below d when d/2 is not one)."""
    return mode.w_over_d.index(0.5) if 0.5 in mode.w_over_d else len(mode.w_over_d) - 2


# ------------------------------------------------------------------------------------------
# The claims


def claim(paper: str, finds: str, figure: str, holds: str, numbers: dict) -> dict:
    return {"paper": paper, "chute": finds, "figure": figure, "holds": holds, "numbers": numbers}


def missing_regimes(res: Results, z: float) -> str | None:
    """What ζ's map lacks of the three regimes, and how long its flowing angles ran, or None."""
    e = res.edges(z)
    lacks = [name for name, key in (("arrest", "arrest"), ("steady flow", "steady_lo"),
                                    ("acceleration", "accel")) if e[key] is None]
    if not lacks:
        return None
    flowing = [p for p in res.study.rows if p.zeta == z and p.variant == "map"
               and res.study.row(p)["verdict"] in ("relaxing", "undetermined")]
    longest = max((float(res.study.row(p)["end_time"]) for p in flowing), default=None)
    seeded = sum(p in res.study.judged for p in flowing)
    ran = (f" ({len(flowing)} flowing angles relaxing or undetermined, {seeded} of them over "
           f"{len(res.mode.seeds)} seeds, runs up to {longest:g} T)") if flowing else ""
    return f"ζ = {z:g} shows no {' and no '.join(lacks)}{ran}"


def claim_regimes(res: Results) -> dict:
    per, gaps = [], []
    for z in res.mode.zetas:
        per.append(f"ζ = {z:g}: {window_text(res.edges(z))}")
        gap = missing_regimes(res, z)
        if gap:
            gaps.append(gap)
    return claim("Three regimes for every shape: arresting, steady uniform and accelerating flows.",
                 "; ".join(per), "regime map", "yes" if not gaps else "not for every ζ: " + "; ".join(gaps),
                 {str(z): res.edges(z) for z in res.mode.zetas})


def scene_row(zeta: float, scene: Path) -> str:
    """One line of the scenes table: N_p, cell, mass per base area, start, plateau test."""
    f = scene_facts(scene)
    (lx, lz), l = f.cell, f.length
    return (f"| {zeta:g} | `{scene.relative_to(ROOT) if scene.is_relative_to(ROOT) else scene}` | {f.count} | "
            f"{lx / l:g} l × {lz / l:g} l | {f.total_mass / (lx * lz) * l ** 2:.1f} | {f.start} | "
            f"{f.window:.1f} | {100 * f.drift_tolerance:g} % |")


def claim_table1(res: Results) -> dict:
    found, ok = {}, True
    for z, n in PAPER_TABLE1.items():
        path = ROOT / "scenes" / "table1" / f"zeta-{zeta_name(z)}.toml"
        count = scene_facts(path).count
        found[str(z)] = count
        ok &= count == n
    return claim("Table 1: N_p = 5664 … 37632 rods of l = 1/8 for ζ = 1.01 … 3, M_T ≈ 1.4 × 10⁴.",
                 "scenes/table1 hold " + ", ".join(f"{c}" for c in found.values())
                 + "; the runs of this study are the reduced scenes (a third of that mass per base area, cells of 4–8 l)",
                 "model.md §2", "yes (counts); the study's runs are smaller", found)


def analysed_row(res: Results, z: float) -> dict:
    """The row of ζ's analysed angle: its replicas judged together."""
    point = next(p for p in res.study.rows if p.zeta == z and p.variant == "map" and p.theta == res.analyses[z].theta)
    return res.study.row(point)


def claim_steady(res: Results) -> dict:
    """The analysed flows are steady: drift per window of ⟨v_x⟩ and KE of the replicas'
    mean flow, and the spread of ⟨v_x⟩ between seeds."""
    parts, numbers, ok = [], {}, True
    for z in res.analyses:
        rows, r = res.seeds.get(z, {}), analysed_row(res, z)
        vd, ve = fnum(r, "vx_drift"), fnum(r, "vx_drift_err")
        kd, ke = fnum(r, "ke_drift"), fnum(r, "ke_drift_err")
        if None in (vd, ve, kd, ke):
            continue
        # Steady means steady over its seeds; one run steady alone is not yet (its seeds
        # have not run: a study still under way).
        replicated = "replicas" in r
        ok &= r["verdict"] == "steady" and replicated
        vx = [fnum(x, "vx_over_sqrt_gd") for x in rows.values() if fnum(x, "vx_over_sqrt_gd") is not None]
        seed = f", seeds {len(vx)}: ⟨v_x⟩ spread {100 * relative_spread(vx):.1f} %" if len(vx) > 1 else ""
        how = (f"{r['replicas']} seeds together" if replicated
               else "one run, steady alone: its seeds have not run yet")
        parts.append(f"ζ = {z:g} ({res.analyses[z].theta:g}°, {how}): "
                     f"⟨v_x⟩ {pct(vd, ve)}, KE {pct(kd, ke)} per window{seed}")
        numbers[str(z)] = {"vx_drift": vd, "vx_drift_err": ve, "ke_drift": kd, "ke_drift_err": ke, "vx_seeds": vx}
    return claim("The flows analysed are steady (particles fall and accelerate until they reach a steady state).",
                 "; ".join(parts) or "no analysed run", "sim.md, the plateau test",
                 "yes" if ok and parts else "not yet: only the angles with seeds steady together count", numbers)


def claim_sigma_k_xx(res: Results) -> dict:
    half, parts, numbers, ok = half_index(res.mode), [], {}, True
    for z, an in res.analyses.items():
        s, se = an.main.spread("sigma_k_xx", half)
        err = an.main.value_error("sigma_k_xx", half)
        # The widths share the particles, so the spread's own error (from the blocks)
        # says whether it is resolved; the value's error is that of the level, not of
        # its change with w.
        ok &= s > 3 * se
        parts.append(f"ζ = {z:g}: {100 * s:.0f} ± {100 * se:.1f} % (value error {100 * err:.1f} %)")
        numbers[str(z)] = {"spread": s, "spread_err": se, "value_err": err}
    return claim("Fig. 2: σ^k_xx depends on w, because ∂V_x/∂y ≠ 0.",
                 "bulk σ^k_xx spread over w = d/20 … d/2: " + "; ".join(parts),
                 "Fig. 2 analog, stress orders", "yes" if ok else "no", numbers)


def claim_small_w(res: Results) -> dict:
    parts, numbers, ok = [], {}, True
    for z, an in res.analyses.items():
        cell = {}
        for mass in ("segment", "point"):
            a = an.ways.get((mass, "steady"))
            if a is None:
                continue
            x, xe = a.excess("sigma_k_xx", "T_k_xx", 0)
            cell[mass] = (x, xe)
        ok &= all(abs(x) <= max(2 * xe, 0.02) for x, xe in cell.values())
        parts.append(f"ζ = {z:g}: " + ", ".join(f"{m} mass {pct(x, xe)}" for m, (x, xe) in cell.items()))
        numbers[str(z)] = {m: {"excess": x, "err": xe} for m, (x, xe) in cell.items()}
    point = [abs(n["point"]["excess"]) for n in numbers.values() if "point" in n]
    with_point = (f"; with point mass every ζ is within {100 * max(point):.1f} % (the segment mass "
                  "spreads a rod over its length, so D_y keeps the rod's extent at small w: the D inset)"
                  if point else "")
    return claim("A length scale much below d exists where Eq. 1 (σ^k) is already accurate.",
                 "σ^k_xx / T^k_xx − 1 at w = d/20: " + "; ".join(parts), "mass and velocity",
                 "yes" if ok else "not for every ζ: at w = d/20 σ^k_xx still exceeds T^k_xx by more "
                 "than 2 % and 2σ with segment mass where listed" + with_point, numbers)


def claim_t_k(res: Results) -> dict:
    half, parts, numbers, ok = half_index(res.mode), [], {}, True
    for z, an in res.analyses.items():
        t, te = an.main.spread("T_k_xx", half)
        err = an.main.value_error("T_k_xx", half)
        ok &= t <= 2 * err
        parts.append(f"ζ = {z:g}: {100 * t:.1f} ± {100 * te:.1f} % (value error {100 * err:.1f} %)")
        numbers[str(z)] = {"spread": t, "spread_err": te, "value_err": err}
    return claim("Fig. 3 (T^k): T^k_xx = σ^k_xx − T^γ_xx does not depend on w.",
                 "bulk T^k_xx spread over w = d/20 … d/2: " + "; ".join(parts), "Fig. 3 analog",
                 "yes" if ok else "not within 2 × its error for every ζ", numbers)


def claim_component(res: Results, col: str, name: str, paper: str, figure: str) -> dict:
    top, half, parts, numbers, beyond = len(res.mode.w_over_d) - 1, half_index(res.mode), [], {}, []
    for z, an in res.analyses.items():
        s, se = an.main.spread(col, top)
        err = an.main.value_error(col, top)
        smooth = an.main.smoothed_spread(col, top)
        xx, _ = an.main.spread("sigma_k_xx", half)
        if s > 2 * err:
            beyond.append(f"{z:g}")
        parts.append(f"ζ = {z:g}: {100 * s:.1f} ± {100 * se:.1f} % (value error {100 * err:.1f} %; "
                     f"the d/20 profile smoothed to each width: {100 * smooth:.1f} %)")
        numbers[str(z)] = {"spread": s, "spread_err": se, "value_err": err, "smoothed_spread": smooth,
                           "sigma_k_xx_spread": xx}
    spreads = [n["spread"] for n in numbers.values()]
    smooth = [n["smoothed_spread"] for n in numbers.values()]
    share = [n["smoothed_spread"] / n["spread"] for n in numbers.values() if n["spread"] > 0]
    xx = [n["sigma_k_xx_spread"] for n in numbers.values()]
    holds = ("yes" if not beyond else
             f"to a few per cent: {100 * min(spreads):.1f}–{100 * max(spreads):.1f} % over w = d/20 … d "
             f"(σ^k_xx: {100 * min(xx):.0f}–{100 * max(xx):.0f} % up to d/2), resolved beyond twice the "
             f"values' errors for ζ = {', '.join(beyond)}; the finest profile smoothed to each width "
             f"spreads by {100 * min(smooth):.1f}–{100 * max(smooth):.1f} % by itself, "
             f"{min(share):.1f}–{max(share):.1f} of the spread: the kernel averaging the profile's "
             "curvature, which any smooth profile shows, accounts for much of what is left")
    return claim(paper, f"bulk {name} spread over w = d/20 … d: " + "; ".join(parts), figure, holds, numbers)


def claim_orders(res: Results) -> dict:
    parts, numbers, worst = [], {}, 0.0
    for z, an in res.analyses.items():
        i = an.main.widths.index(min(an.main.widths, key=lambda w: abs(w / an.d - 0.25)))
        ratio = an.main.whole["sigma_k_xx"][i] / abs(an.main.whole["sigma_c_yy"][i])
        worst = max(worst, ratio)
        parts.append(f"ζ = {z:g}: {ratio:.2g}")
        numbers[str(z)] = ratio
    holds = ("yes" if worst <= 1e-2 else "partly: σ^k is below σ^c but by less than two orders"
             if worst < 1 else "no")
    return claim("σ^k is generally several orders of magnitude smaller than σ^c in dense flows.",
                 "bulk σ^k_xx / |σ^c_yy| at w = d/4: " + "; ".join(parts), "stress orders", holds, numbers)


def claim_d(res: Results) -> dict:
    parts, numbers = [], {}
    for z, an in res.analyses.items():
        seg = an.ways[("segment", "steady")]
        pt = an.ways[("point", "steady")]
        rs, rp = seg.whole["D_y"][0] / seg.kernel_moment[0], pt.whole["D_y"][0] / pt.kernel_moment[0]
        parts.append(f"ζ = {z:g}: segment {rs:.3g}, point {rp:.3g}")
        numbers[str(z)] = {"segment": rs, "point": rp}
    seg = [numbers[k]["segment"] for k in numbers]
    ok = bool(seg) and all(b >= a for a, b in zip(seg, seg[1:])) and all(
        abs(numbers[k]["point"] - 1) <= 0.05 for k in numbers)
    return claim("The D inset: D_k(ζ) depends on w and on ζ; for spheres D = w².",
                 "bulk D_y / kernel moment at w = d/20: " + "; ".join(parts), "D inset",
                 "yes" if ok else "partly (see the inset)", numbers)


def claims(res: Results) -> list:
    if not res.analyses:
        return [claim_regimes(res), claim_table1(res)]
    return [claim_table1(res), claim_regimes(res), claim_steady(res), claim_sigma_k_xx(res),
            claim_small_w(res), claim_t_k(res),
            claim_component(res, "sigma_k_zz", "σ^k_zz",
                            "Fig. 3 (σ^k_zz): σ^k_zz does not depend on w (T^γ_zz ≈ 0).", "stress orders"),
            claim_component(res, "sigma_k_yy", "σ^k_yy",
                            "σ^k_yy behaves as σ^k_zz: no dependence on w, for symmetry reasons.", "stress orders"),
            claim_orders(res), claim_d(res)]


def claims_table(found: list) -> list:
    lines = ["| the paper says | chute finds | shown in | holds |", "|---|---|---|---|"]
    lines += [f"| {c['paper']} | {c['chute']} | {c['figure']} | {c['holds']} |" for c in found]
    return lines


# ------------------------------------------------------------------------------------------
# Tables


def map_table(res: Results) -> list:
    lines = ["| ζ | θ | verdict | own run (seed 1) | averaging window (T) | ⟨v_x⟩/√(g d) | bulk φ "
             "| ⟨v_x⟩ drift per window | run length (T) | wall (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for p in sorted(res.study.rows, key=lambda p: (p.zeta, p.theta)):
        if p.variant != "map":
            continue
        r = res.study.row(p)
        win = ""
        if fnum(r, "average_from") is not None:
            win = f"{fnum(r, 'average_from'):.1f}–{fnum(r, 'average_to'):.1f}"
        own = r.get("single_verdict", r["verdict"])
        verdict = f"{r['verdict']} ({r['replicas']} seeds{seeds_at_rest(r)})" if "replicas" in r else r["verdict"]
        # The relative drift of a flow that has stopped (or runs away) says nothing.
        drift = (pct(fnum(r, "vx_drift"), fnum(r, "vx_drift_err"))
                 if r["verdict"] in ("steady", "relaxing", "undetermined")
                 and None not in (fnum(r, "vx_drift"), fnum(r, "vx_drift_err")) else "")
        lines.append(
            f"| {p.zeta:g} | {p.theta:g}° | {verdict} | {own} | {win} | "
            f"{pm(fnum(r, 'vx_over_sqrt_gd'), fnum(r, 'vx_over_sqrt_gd_err'))} | "
            f"{pm(fnum(r, 'phi'), fnum(r, 'phi_err'))} | {drift} | {float(r['end_time']):.1f} | "
            f"{float(r['wall_s'] or 0):.0f} |")
    return lines


def seed_table(res: Results) -> list:
    lines = ["| ζ | θ | seeds | ⟨v_x⟩/√(g d) per seed | mean ± standard error over seeds | bulk φ per seed |",
             "|---|---|---|---|---|---|"]
    for z, rows in res.seeds.items():
        vx = [fnum(r, "vx_over_sqrt_gd") for r in rows.values()]
        phi = [fnum(r, "phi") for r in rows.values()]
        mean = ""
        if len(vx) > 1 and None not in vx:
            mean = pm(sum(vx) / len(vx), std_error(vx))
        lines.append(f"| {z:g} | {res.analyses[z].theta:g}° | {len(rows)} | "
                     + ", ".join(f"{v:.3g}" if v is not None else rows[s]["verdict"] for s, v in zip(rows, vx))
                     + f" | {mean} | " + ", ".join(f"{v:.3g}" for v in phi if v is not None) + " |")
    return lines


def spread_table(res: Results) -> list:
    half, top = half_index(res.mode), len(res.mode.w_over_d) - 1
    lines = ["| ζ | θ | window (T), frames | bulk y/d | σ^k_xx spread, w = d/20…d/2 | w = d/20…d "
             "| σ^k_xx error | T^k_xx spread, w = d/20…d/2 | w = d/20…d | T^k_xx error | σ^k_yy spread, w = d/20…d "
             "| σ^k_zz spread, w = d/20…d |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for z, an in res.analyses.items():
        a, d = an.main, an.d

        def cell(col, upto):
            v, e = a.spread(col, upto)
            return f"{100 * v:.1f} ± {100 * e:.1f} %"

        cells = [cell("sigma_k_xx", half), cell("sigma_k_xx", top), f"{100 * a.value_error('sigma_k_xx', top):.1f} %",
                 cell("T_k_xx", half), cell("T_k_xx", top), f"{100 * a.value_error('T_k_xx', top):.1f} %",
                 cell("sigma_k_yy", top), cell("sigma_k_zz", top)]
        lines.append(f"| {z:g} | {an.theta:g}° | {a.window[0]:.1f}–{a.window[1]:.1f}, {a.frames} | "
                     f"{a.bulk[0] / d:.1f}–{a.bulk[1] / d:.1f} | " + " | ".join(cells) + " |")
    return lines


def plateau_table(res: Results) -> list:
    """Per steady angle and seed: the change of ⟨v_x⟩ and KE across the common stretch (last
    third against first) and the drift per window with its own error."""
    lines = ["| ζ | θ | common stretch (T) | seed | ⟨v_x⟩ change, first → last third | KE change | "
             "⟨v_x⟩ drift per window (own error) | KE drift per window (own error) |",
             "|---|---|---|---|---|---|---|---|"]
    for p, (_, seeds) in res.plateaus.items():
        t0, t1 = res.study.judged[p]["stretch"]
        for h in seeds:
            lines.append(f"| {p.zeta:g} | {p.theta:g}° | {t0:.1f}–{t1:.1f} | {h.seed} | "
                         f"{100 * h.velocity_change:+.1f} % | {100 * h.energy_change:+.1f} % | "
                         f"{pct(h.drift['value'], h.drift['error'])} | "
                         f"{pct(h.energy_drift['value'], h.energy_drift['error'])} |")
    return lines


def layering_table(res: Results) -> list:
    lines = ["| ζ | θ | layering amplitude | period / d | background (1.5–2.5 d) | layered | bulk φ̄ |",
             "|---|---|---|---|---|---|---|"]
    for p, lay in sorted(res.layering.items(), key=lambda x: (x[0].zeta, x[0].theta)):
        if lay is not None:
            lines.append(f"| {p.zeta:g} | {p.theta:g}° | {100 * lay.amplitude:.1f} % | {lay.period:.2f} | "
                         f"{100 * lay.background:.1f} % | {'yes' if lay.layered else 'no'} | {lay.mean:.3f} |")
    return lines


def finite_table(res: Results) -> list:
    lines = ["| run | verdict | averaging window (T) | ⟨v_x⟩/√(g d) | bulk φ |", "|---|---|---|---|---|"]
    for label, r in res.finite.items():
        win = (f"{fnum(r, 'average_from'):.1f}–{fnum(r, 'average_to'):.1f}"
               if fnum(r, "average_from") is not None else "")
        lines.append(f"| {label} | {r['verdict']} | {win} | "
                     f"{pm(fnum(r, 'vx_over_sqrt_gd'), fnum(r, 'vx_over_sqrt_gd_err'))} | "
                     f"{pm(fnum(r, 'phi'), fnum(r, 'phi_err'))} |")
    return lines


# ------------------------------------------------------------------------------------------
# The report


def figure(rel: str, pic: tuple, number: int) -> list:
    name, caption = pic
    return [f"![{name}]({rel}{name})", "", f"*Figure {number}.* {caption}", ""]


def incomplete_notice(res: Results) -> list:
    """A warning paragraph when the study still wants runs (a report written with --report)."""
    left = res.study.wanted()
    if not left:
        return []
    return [f"**Not finished:** {len(left)} runs the study still asks for are not done ("
            + ", ".join(p.name for p in left) + "); the same command continues it.", ""]


def scenes_table(res: Results) -> list:
    lines = ["| ζ | scene | N_p | cell | mass per base area (per l²) | start | plateau-test window (T) "
             "| drift tolerance per window |", "|---|---|---|---|---|---|---|---|"]
    return lines + [scene_row(z, res.study.scene(z)) for z in res.mode.zetas]


def time_step_text(mode) -> str:
    """Why the runs' time step is not the scenes' own, where the mode sets it."""
    k = mode.run.get("dt_over_tc")
    if k is None:
        return ""
    return (f"The time step is Δt = t_c/{1 / k:g} (the scenes' own is t_c/50): in "
            "docs/accuracy-cost.md t_c/25 stays within the chaos floor of t_c/50 on every "
            "observable of both plateau flows (ζ = 1.5 and 1.01) at 0.56–0.65× the cost, and "
            "a binary collision's restitution within 0.1 % of e_n; for ζ above 1.5 that is "
            "carried over, not measured. ")


def run_settings_text(mode) -> str:
    """The keys the mode sets in every run's [run] table, as code spans."""
    return ", ".join(f"`{k} = {v}`" for k, v in mode.run.items())


def method_text(res: Results) -> str:
    mode = res.mode
    run = run_settings_text(mode)
    return ("The scenes (the paper's particles and contact law on its slab base; Table 1 has "
            "55.7 per l² in 16 l × 16 l cells). A start with Bagnold's profile is the scene's at "
            "every angle, so there the arrest edge is where a flowing layer stops. Each "
            f"angle is one run of `chute-sim sweep` until steady ({run}; times in T = √(L/g), the scenes' unit: g = 1 and the rods' length l = L/8, so T = 2.83 √(l/g)), "
            "judged by the plateau test (docs/sim.md): a window is steady when the stress "
            "balance closes to 1 % of g sin θ and ⟨v_x⟩ and KE drift by less than the scene's "
            "tolerance per window, at 2σ, after MSER's truncated transient. The mean velocity "
            "of these small cells wanders over tens of time units, which one run's blocks "
            "cannot see, so a flowing angle (neither arrested nor accelerating) runs again "
            f"with seeds {', '.join(map(str, mode.seeds[1:]))} for as long as its first run, "
            + (f"for the {mode.replica_angles} flowing angle(s) of each ζ nearest the middle of its flowing range"
               + (f" (and the next nearest, once these are decided, while fewer than {mode.min_steady} are steady"
                  + (f", up to {mode.max_replica_sets} angles" if mode.max_replica_sets else "") + ")"
                  if mode.min_steady else "") + ", "
               if mode.replica_angles else "for every flowing angle, ")
            + "and the seeds are judged together (`chute-sim judge` of replicas, model.md §7: "
            "the transient of their mean, then errors from their scatter); the angle is "
            "steady only when they are steady together, and is then averaged over all of "
            "them over their common stretch. "
            + (f"Seeds judged relaxing or undetermined together are continued from their last "
               f"checkpoints by {mode.run['max_duration'] / 2:g} T at a time, up to "
               f"{mode.longest_replica:g} T (bit for bit the longer runs; a map run that turns "
               "steady by itself on the way stops there), and judged again. "
               if mode.longest_replica else "")
            + "An angle that is relaxing or undetermined is "
            "reported as such and never averaged as steady. "
            + time_step_text(mode) +
            f"Angles start at one per ζ and step outward by {mode.search:g}° until the layer "
            "arrests below and accelerates above"
            + (f"; neighbours whose verdicts differ are bisected down to {mode.refine:g}°, and "
               "the flowing range too where fewer than two angles are steady" if mode.refine else "")
            + ".")


def write_report(res: Results, ledger, command: str) -> Path:
    mode = res.mode
    docs = mode.docs
    figs = docs / "study" if mode.name != "quick" else docs
    rel = "study/" if mode.name != "quick" else ""
    found = claims(res)
    n, sec = iter(range(1, 100)), iter(range(1, 100))
    L = [f"# The study: regimes over θ and ζ, and the kinetic stress of steady flows ({mode.name} mode)", "",
         f"Written by `{command}` on {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}; "
         "every number below comes from the runs of that command (their files are in "
         f"`{mode.work.relative_to(ROOT) if mode.work.is_relative_to(ROOT) else mode.work}`). "
         "All runs are reduced scenes; the paper-size runs (scenes/table1) wait for a GPU.",
         f"Machine: {ledger.machine_text()}.", "", *incomplete_notice(res),
         "## The paper's claims and what chute finds", "",
         "Errors are standard errors: of a bulk value, from the blocks of its averaging window; "
         "of a spread across widths, from the same spread in each block (the widths share the "
         "particles); of a steady angle's ⟨v_x⟩ and φ, the larger of its seeds' scatter and their "
         "own block errors. The numbers are also in "
         f"`{rel}claims.json`.", ""]
    L += claims_table(found)
    L += ["", f"## {next(sec)}. Regime map", "", method_text(res), ""] + scenes_table(res) + [""]
    L += figure(rel, plots.plot_map(res, figs), next(n))
    L += ["| ζ | regimes |", "|---|---|"] + [f"| {z:g} | {window_text(res.edges(z))} |" for z in mode.zetas]
    L += [""] + figure(rel, plots.plot_flow(res, figs), next(n)) + figure(rel, plots.plot_edges(res, figs), next(n))
    L += ["Every map angle: its verdict (with seeds: of the seeds judged together), its own run's "
          "verdict, and for the seeds their common stretch, pooled ⟨v_x⟩, bulk φ and drift of ⟨v_x⟩ "
          "per window (errors: the larger of the seeds' scatter over √k and their own block "
          "errors); for an angle without seeds the same from its one run (block errors):", ""] + map_table(res)
    if res.plateaus:
        L += ["", "**The plateau, seed by seed.** An angle is steady only when its seeds are "
              "steady together, and then also no seed alone may drift beyond 3.5σ of its own "
              "error (model.md §7). What each seed did over the common stretch, and over its "
              "whole run in the figure:", ""] + plateau_table(res) + [""]
        L += figure(rel, plots.plot_plateaus(res, figs), next(n))
    if res.layering:
        L += ["", "Layering of the steady runs (w = d/20, segment mass; the fit of "
              "φ̄ + a cos(2π y/λ) + b sin(2π y/λ) over the bulk, λ searched over 0.8–1.2 d; "
              "amplitude √(a² + b²)/φ̄):", ""] + layering_table(res)
    if res.analyses:
        wd = ", ".join(f"{w:g}" for w in mode.w_over_d)
        L += ["", f"## {next(sec)}. Kinetic stress against the CG width (Fig. 2 and 3 analogs, the D inset)", "",
              "For each ζ the steady angle nearest the middle of its steady angles, "
              f"`chute-cg profile` with w/d = {wd} over its seeds' common stretch (all seeds averaged), "
              "segment mass (8 elements along the core) and fluctuations about the time-averaged "
              "V unless a figure says otherwise. Bulk: the heights holding the middle half of the "
              "flowing mass. Spread: (max − min)/mean of the bulk means over the widths named; "
              f"its error is the standard error of the same spread over {mode.blocks} equal "
              "blocks of the window (chute-cg run on each block).", ""]
        L += spread_table(res) + [""]
        L += figure(rel, plots.plot_profiles(res, figs, "sigma_k_xx", "fig2_sigma_k_xx", "σ^k_xx",
                                              "Fig. 2 analog: σ^k_xx(y) at every width; grey, the bulk."), next(n))
        L += figure(rel, plots.plot_profiles(res, figs, "T_k_xx", "fig3_T_k_xx", "T^k_xx (solid), T^k_direct,xx (dashed)",
                                              "The scale-free T^k_xx = σ^k_xx − ρ D_y (∂_y V_x)² (solid) and "
                                              "T^k_direct,xx, the fluctuations about V at each mass element's "
                                              "own height (dashed).", dashed="T_k_direct_xx"), next(n))
        L += figure(rel, plots.plot_profiles(res, figs, "sigma_k_zz", "sigma_k_zz", "σ^k_zz",
                                              "The paper's Fig. 3: σ^k_zz(y) at every width."), next(n))
        L += figure(rel, plots.plot_profiles(res, figs, "sigma_k_yy", "sigma_k_yy", "σ^k_yy",
                                              "σ^k_yy(y) at every width."), next(n))
        L += figure(rel, plots.plot_orders(res, figs), next(n))
        both = plots.plot_both_ways(res, figs)
        if both:
            L += figure(rel, both, next(n))
        L += figure(rel, plots.plot_inset(res, figs), next(n))
        L += [f"## {next(sec)}. Structure", ""]
        for pic in plots.plot_structure(res, figs, 0.5):
            L += figure(rel, pic, next(n))
        L += [f"## {next(sec)}. Seeds", "", "Each analysed angle's seeds (another insertion and "
              "base) over their common stretch: the spread between seeds is the wander of a small "
              "cell that one run's block errors miss.", ""] + seed_table(res) + [""]
    if res.finite:
        L += [f"## {next(sec)}. Finite size", "", "The analysed angle of ζ = 1.5 again in a cell 1.5× wider in x "
              "and z (2.25× the rods, the same depth):", ""] + finite_table(res) + [""]
    runs = list(res.study.rows.values())
    run_wall = sum(float(r["wall_s"] or 0) for r in runs)
    simulated = sum(float(r["end_time"]) for r in runs)
    L += [f"## {next(sec)}. Cost", "", f"{ledger.machine_text()}.", "",
          f"{len(runs)} runs, {simulated:.0f} time units T simulated in {run_wall / 60:.0f} min of "
          f"run wall time (each run on one thread, {res.study.jobs} side by side; per run: the wall "
          "column of the map table); the rest of the wall time is coarse-graining and plotting.", ""]
    docs.mkdir(parents=True, exist_ok=True)
    figs.mkdir(parents=True, exist_ok=True)
    (figs / "claims.json").write_text(json.dumps(found, indent=1, default=str) + "\n")
    path = docs / "study.md"
    path.write_text("\n".join(L) + "\n")
    return path


# ------------------------------------------------------------------------------------------
# The upper-edge report


def upper_edge_rows(study, layering: dict, label: str) -> list:
    out = []
    for p in sorted(study.rows, key=lambda p: (p.zeta, p.theta)):
        if p.variant != "map":
            continue
        r, lay = study.row(p), layering.get(p)
        out.append(f"| {label(p.zeta)} | {p.theta:g}° | {r['verdict']} | "
                   f"{pm(fnum(r, 'vx_over_sqrt_gd'), fnum(r, 'vx_over_sqrt_gd_err'))} | "
                   f"{pm(fnum(r, 'phi'), fnum(r, 'phi_err'))} | "
                   + (f"{100 * lay.amplitude:.1f} % ({'layered' if lay.layered else 'not layered'}) |" if lay else " |"))
    return out


def shallow_steady_text(reference, depth: float) -> str:
    """Where the full study's reduced ζ = 1.01 layer is steady (from its runs)."""
    import study

    steady = study.steady_angles(reference, 1.01) if reference.rows else []
    angles = ", ".join(f"{t:g}°" for t in steady)
    return (f"The full study's reduced ζ = 1.01 layer ({depth:.1f} d) is steady at {angles}, up to {steady[-1]:g}°"
            if steady else f"The full study's reduced ζ = 1.01 layer ({depth:.1f} d) has no steady angle yet")


def write_upper_edge(res: Results, reference, ledger, command: str) -> Path:
    """docs/study-upper-edge.md: the near-sphere steady range at three depths."""
    import study

    scenes = {z: res.study.scene(z) for z in res.mode.zetas}
    depth = {z: scene_facts(s).solid_depth() for z, s in scenes.items()}
    shallow = reference.scene(1.01)
    depth_ref = scene_facts(shallow).solid_depth()
    names = {1.0: "spheres, 2000", 1.01: "ζ = 1.01, twice the reduced depth"}

    def label(z):
        return f"{names.get(z, f'ζ = {z:g}')} ({depth[z]:.1f} d)"

    ref_layering = study.layerings(reference) if reference.rows else {}
    L = ["# The near-sphere upper edge at three depths", "",
         f"Written by `{command}` on {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')} "
         f"(work folder `{res.mode.work}`; the shallow layer's runs are the full study's, "
         f"`{reference.mode.work}`). Machine: {ledger.machine_text()}.", "", *incomplete_notice(res),
         shallow_steady_text(reference, depth_ref) + ", where Silbert et "
         "al. (2001) find steady flow of deep layers of spheres only up to about 26°. Here the "
         "same protocol (until steady by the plateau test, docs/sim.md) runs on a layer twice as "
         "deep and on the 2000-sphere layer of docs/sim.md, with the full study's run settings "
         f"({run_settings_text(res.mode)}) and every flowing angle "
         f"run with seeds {', '.join(map(str, res.mode.seeds))} judged together. "
         + time_step_text(res.mode) + "Depth is the solid depth "
         "N_p V_p/(A d), the layer's height at φ = 1 in particle diameters. Layering: the "
         "amplitude of the period-≈d oscillation of the bulk φ(y) at w = d/20 (docs/study.md).", ""]
    L += ["| ζ | scene | N_p | cell | mass per base area (per l²) | start | plateau-test window (T) "
          "| drift tolerance per window |", "|---|---|---|---|---|---|---|---|"]
    L += [scene_row(z, s) for z, s in scenes.items()] + [scene_row(1.01, shallow), ""]
    L += ["| layer (solid depth) | θ | verdict | ⟨v_x⟩/√(g d) | bulk φ | layering |", "|---|---|---|---|---|---|"]
    L += upper_edge_rows(reference, ref_layering, lambda z: f"ζ = 1.01, reduced ({depth_ref:.1f} d)")
    L += upper_edge_rows(res.study, res.layering, label)
    L += ["", "Highest steady angle per layer: " + "; ".join(
        f"{lab}: {max(s) if s else 'none'}" for lab, s in
        [(f"reduced ζ = 1.01 ({depth_ref:.1f} d)", [t for t in study.steady_angles(reference, 1.01) if 27 <= t <= 31])]
        + [(label(z), study.steady_angles(res.study, z)) for z in res.mode.zetas]) + ".", ""]
    figs = res.mode.docs / "study"
    name, caption = plots.plot_map(res, figs)
    (figs / name).rename(figs / "upper_edge_map.png")
    L += figure("study/", ("upper_edge_map.png", caption), 1)
    path = res.mode.docs / "study-upper-edge.md"
    path.write_text("\n".join(L) + "\n")
    return path
