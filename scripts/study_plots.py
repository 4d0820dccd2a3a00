"""The study's figures (matplotlib, headless). Each function saves one PNG into `folder` and
returns (file name, caption); every axis carries its unit. Quantities are in the scenes'
units (g = 1, rod length l = 1/8, ρ_p = 2500: mass M, length L, time T)."""

import csv
import math
from pathlib import Path

from study_cg import LAYERED, read_profiles

STRESS = "M L⁻¹ T⁻²"
VERDICT_STYLE = {
    "arrested": ("s", "tab:blue"),
    "steady": ("o", "tab:green"),
    "relaxing": ("v", "tab:purple"),
    "undetermined": ("D", "tab:gray"),
    "accelerating": ("^", "tab:red"),
    "blow-up": ("x", "black"),
}
WAY_STYLE = {
    ("segment", "steady"): ("o", "-"),
    ("point", "steady"): ("s", "--"),
    ("segment", "per-frame"): ("^", ":"),
    ("point", "per-frame"): ("v", "-."),
}


# The caption of each figure, by its file name.
CAPTIONS = {
    "regime_map": ("Top: chute-sim's verdict of every map angle (the plateau test, docs/sim.md; "
        "for an angle with seeds, the verdict of its seeds judged together). "
        "Bottom: the layering of the steady runs, the amplitude of the period-≈d "
        "oscillation of the bulk solid fraction at w = d/20 relative to its mean; above "
        "the dashed line (and three times the fit at periods no layer has) a bulk counts "
        "as layered."),
    "flow_vs_theta": ("Steady angles only: the mean flow velocity of their seeds over the common "
        "stretch in units of √(g d), and the bulk solid fraction; error bars are the larger "
        "of the seeds' scatter over √k and their own block errors."),
    "plateaus": ("Every steady angle's seeds: ⟨v_x⟩ in means over 5 T (T = √(L/g), the "
        "scenes' time unit), their mean (black), and the common stretch over which they were "
        "judged steady together and averaged (green); the legend gives each seed's change "
        "of ⟨v_x⟩ from the first third of the stretch to the last."),
    "steady_window": ("The steady window against ζ: steady angles (green), the highest arrested and "
        "the lowest accelerating angle of each ζ; grey, the steady range Silbert et al. "
        "report for deep layers of spheres."),
    "stress_orders": ("Bulk means (the heights holding the middle half of the mass) of the contact "
        "stress (its magnitude) and of the kinetic stress against the CG "
        "width, segment mass, fluctuations about the time-averaged V; error bars from "
        "the blocks of the averaging window."),
    "mass_and_velocity": ("Bulk σ^k_xx (red) and T^k_xx (blue) against w: segment mass (8 elements along "
        "the core) or point mass at the centre, and fluctuations about the time-averaged "
        "CG velocity (`--kinetic steady`) or about each frame's (`per-frame`); the same "
        "run and window for all four."),
    "inset_D": ("The D inset: the bulk D_y divided by the kernel's second moment (0.9733 w², "
        "what a point mass gives in a uniform region, the paper's D(1) = w²), with "
        "segment mass (rising with ζ) and point mass."),
}


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, folder: Path, name: str) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    fig.savefig(folder / f"{name}.png", dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    return f"{name}.png"


def fnum(row: dict, key: str) -> float | None:
    v = row.get(key)
    return float(v) if v not in (None, "") else None


def plot_plateaus(res, folder: Path) -> tuple:
    """Each steady angle's seeds: ⟨v_x⟩ in 5-unit means over their runs, their mean, and
    the common stretch over which they were judged and averaged."""
    plt = pyplot()
    n = len(res.plateaus)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.4 * rows), squeeze=False)
    for ax, (p, (d, seeds)) in zip(axes.flat, res.plateaus.items()):
        scale = math.sqrt(d)  # √(g d), g = 1
        t0, t1 = res.study.judged[p]["stretch"]
        ax.axvspan(t0, t1, color="tab:green", alpha=0.12, label="common stretch")
        for h in seeds:
            ax.plot(h.times, [v / scale for v in h.velocity], lw=1,
                    label=f"seed {h.seed}: {100 * h.velocity_change:+.1f} % across")
        k = min(len(h.times) for h in seeds)
        mean = [sum(h.velocity[i] for h in seeds) / len(seeds) / scale for i in range(k)]
        ax.plot(seeds[0].times[:k], mean, color="black", lw=2, label="mean of the seeds")
        ax.set_title(f"ζ = {p.zeta:g}, θ = {p.theta:g}°")
        ax.set_xlabel("t (T)"), ax.set_ylabel("⟨v_x⟩ / √(g d) (1)")
        ax.legend(fontsize=6, loc="best")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    return save(fig, folder, "plateaus"), CAPTIONS["plateaus"]


def plot_map(res, folder: Path) -> tuple:
    """The verdict of every map run, and below it the layering amplitude of the steady ones."""
    plt = pyplot()
    zetas = res.mode.zetas
    fig, (ax, lay) = plt.subplots(2, 1, figsize=(8, 0.6 * len(zetas) + 4.6), sharex=True,
                                  gridspec_kw={"height_ratios": [len(zetas) * 0.6 + 0.6, 2.6]})
    shown = set()
    for i, z in enumerate(zetas):
        for t, v in sorted(res.study.verdicts(z).items()):
            m, c = VERDICT_STYLE.get(v, ("?", "black"))
            ax.scatter([t], [i], marker=m, color=c, s=60, label=None if v in shown else v)
            shown.add(v)
        pts = sorted((p.theta, l.amplitude) for p, l in res.layering.items() if p.zeta == z and l)
        if pts:
            lay.plot([p[0] for p in pts], [100 * p[1] for p in pts], marker="o", label=f"ζ = {z:g}")
    ax.set_yticks(range(len(zetas)), [f"ζ = {z:g}" for z in zetas])
    ax.set_ylim(-0.6, len(zetas) - 0.4)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, 1.32), ncol=6, frameon=False)
    lay.set_xlabel("inclination θ (degrees)")
    lay.set_ylabel("layering of φ(y) (%)")
    lay.axhline(100 * LAYERED, color="gray", ls="--", lw=1)
    lay.set_ylim(bottom=0, top=max([2.5 * 100 * LAYERED] + [1.1 * y for line in lay.lines for y in line.get_ydata()]))
    lay.grid(alpha=0.3)
    if lay.lines[1:]:
        lay.legend(fontsize=7, ncol=3)
    else:
        lay.text(0.5, 0.5, "no steady run", transform=lay.transAxes, ha="center", color="gray")
    return save(fig, folder, "regime_map"), CAPTIONS["regime_map"]


def plot_flow(res, folder: Path) -> tuple:
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for z in res.mode.zetas:
        pts = sorted((p.theta, res.study.row(p)) for p in res.study.rows
                     if p.zeta == z and p.variant == "map" and res.study.row(p)["verdict"] == "steady")
        if not pts:
            continue
        th = [t for t, _ in pts]
        a1.errorbar(th, [fnum(r, "vx_over_sqrt_gd") for _, r in pts],
                    [fnum(r, "vx_over_sqrt_gd_err") or 0 for _, r in pts], marker="o", capsize=3,
                    label=f"ζ = {z:g}")
        ph = [(t, fnum(r, "phi"), fnum(r, "phi_err") or 0) for t, r in pts if fnum(r, "phi")]
        a2.errorbar([x[0] for x in ph], [x[1] for x in ph], [x[2] for x in ph], marker="o",
                    capsize=3, label=f"ζ = {z:g}")
    a1.set_xlabel("θ (degrees)"), a1.set_ylabel("⟨v_x⟩ / √(g d) (1)")
    a2.set_xlabel("θ (degrees)"), a2.set_ylabel("bulk solid fraction φ (1)")
    a1.legend(fontsize=7), a2.legend(fontsize=7)
    return save(fig, folder, "flow_vs_theta"), CAPTIONS["flow_vs_theta"]


def plot_edges(res, folder: Path) -> tuple:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([0.97, 0.97], [20, 26], color="gray", lw=6, alpha=0.5,
            label="spheres, Silbert et al. 2001: steady ≈ 20–26°")
    for z in res.mode.zetas:
        e = res.edges(z)
        steady = [t for t, v in res.study.verdicts(z).items() if v == "steady"]
        if e["steady_lo"] is not None:
            ax.plot([z, z], [e["steady_lo"], e["steady_hi"]], color="tab:green", lw=2, alpha=0.6)
        ax.scatter([z] * len(steady), steady, marker="o", color="tab:green", s=25)
        if e["arrest"] is not None:
            ax.scatter([z], [e["arrest"]], marker="s", color="tab:blue")
        if e["accel"] is not None:
            ax.scatter([z], [e["accel"]], marker="^", color="tab:red")
    ax.scatter([], [], marker="o", color="tab:green", label="steady runs")
    ax.scatter([], [], marker="s", color="tab:blue", label="highest arrested")
    ax.scatter([], [], marker="^", color="tab:red", label="lowest accelerating")
    ax.set_xlabel("aspect ratio ζ (1)"), ax.set_ylabel("θ (degrees)")
    ax.legend(fontsize=8, loc="lower right")
    return save(fig, folder, "steady_window"), CAPTIONS["steady_window"]


def layer_top(profiles: dict) -> float:
    """The highest grid point where the largest width still sees 0.1 % of its peak density."""
    cols = profiles[max(profiles)]
    peak = max(r or 0.0 for r in cols["rho"])
    return max(y for y, r in zip(cols["y"], cols["rho"]) if (r or 0.0) > 1e-3 * peak)


def plot_profiles(res, folder: Path, column: str, name: str, label: str, caption: str,
                  dashed: str | None = None) -> tuple:
    """Profiles of `column` against y/d at every width, one panel per analysed ζ."""
    plt = pyplot()
    zs = list(res.analyses)
    ncol = 2 if len(zs) > 1 else 1
    nrow = (len(zs) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 4 * nrow), squeeze=False)
    for ax, z in zip(axes.flat, zs):
        an = res.analyses[z]
        a, d = an.main, an.d
        prof = read_profiles(a.out)
        for w in a.widths:
            cols = prof[w]
            ys = [y / d for y, v in zip(cols["y"], cols[column]) if v is not None]
            vs = [v for v in cols[column] if v is not None]
            line, = ax.plot(vs, ys, lw=1.1, label=f"w = {w / d:.2g} d")
            if dashed:
                dv = [(y / d, v) for y, v in zip(cols["y"], cols[dashed]) if v is not None]
                ax.plot([v for _, v in dv], [y for y, _ in dv], ls="--", lw=1.1, color=line.get_color())
        ax.axhspan(a.bulk[0] / d, a.bulk[1] / d, color="gray", alpha=0.1, label="bulk")
        ax.set_ylim(0, layer_top(prof) / d + 1)
        ax.set_title(f"ζ = {z:g}, θ = {an.theta:g}°")
        ax.set_xlabel(f"{label} ({STRESS})"), ax.set_ylabel("y / d (1)")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(zs):]:
        ax.set_visible(False)
    fig.tight_layout()
    return save(fig, folder, name), caption


def plot_orders(res, folder: Path) -> tuple:
    """Bulk σ^c and σ^k components against w on a log axis, one panel per ζ."""
    plt = pyplot()
    zs = list(res.analyses)
    ncol = 3 if len(zs) > 2 else len(zs)
    nrow = (len(zs) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 3.6 * nrow), squeeze=False)
    spec = [("sigma_c_yy", "|σ^c_yy|", "black"), ("sigma_c_xx", "|σ^c_xx|", "gray"),
            ("sigma_k_xx", "σ^k_xx", "tab:red"), ("sigma_k_yy", "σ^k_yy", "tab:blue"),
            ("sigma_k_zz", "σ^k_zz", "tab:green"), ("T_k_xx", "T^k_xx", "tab:orange")]
    for ax, z in zip(axes.flat, zs):
        an = res.analyses[z]
        a = an.main
        wd = [w / an.d for w in a.widths]
        for col, lab, colour in spec:
            vals = [abs(v) for v in a.whole[col]]
            if all(v > 0 for v in vals):
                errs = [a.error(col, i) for i in range(len(wd))]
                ax.errorbar(wd, vals, errs, marker="o", ms=3, capsize=2, color=colour, label=lab)
        ax.set_xscale("log"), ax.set_yscale("log")
        ax.set_title(f"ζ = {z:g}, θ = {an.theta:g}°")
        ax.set_xlabel("w / d (1)"), ax.set_ylabel(f"bulk stress ({STRESS})")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(zs):]:
        ax.set_visible(False)
    fig.tight_layout()
    return save(fig, folder, "stress_orders"), CAPTIONS["stress_orders"]


def plot_both_ways(res, folder: Path) -> tuple | None:
    """σ^k_xx and T^k_xx against w with both mass models and both velocity fields."""
    zs = [z for z, an in res.analyses.items() if len(an.ways) == 4]
    if not zs:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(zs), figsize=(5.6 * len(zs), 4.2), squeeze=False)
    for ax, z in zip(axes.flat, zs):
        an = res.analyses[z]
        for (mass, kinetic), a in sorted(an.ways.items()):
            marker, ls = WAY_STYLE[(mass, kinetic)]
            wd = [w / an.d for w in a.widths]
            for col, colour in (("sigma_k_xx", "tab:red"), ("T_k_xx", "tab:blue")):
                errs = [a.error(col, i) for i in range(len(wd))]
                ax.errorbar(wd, a.whole[col], errs, marker=marker, ls=ls, color=colour, ms=4,
                            capsize=2, label=f"{'σ^k_xx' if col == 'sigma_k_xx' else 'T^k_xx'}, {mass} mass, V {kinetic}")
        ax.set_xscale("log")
        ax.set_title(f"ζ = {z:g}, θ = {an.theta:g}°")
        ax.set_xlabel("w / d (1)"), ax.set_ylabel(f"bulk stress ({STRESS})")
        ax.legend(fontsize=6)
    fig.tight_layout()
    return save(fig, folder, "mass_and_velocity"), CAPTIONS["mass_and_velocity"]


def plot_inset(res, folder: Path) -> tuple:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for z, an in res.analyses.items():
        wd = [w / an.d for w in an.main.widths]
        for mass, marker, ls in (("segment", "o", "-"), ("point", "x", "--")):
            a = an.ways[(mass, "steady")]
            ax.plot(wd, [x / m for x, m in zip(a.whole["D_y"], a.kernel_moment)], marker=marker,
                    ls=ls, label=f"ζ = {z:g}, {mass}")
    ax.set_xscale("log")
    ax.set_xlabel("w / d (1)"), ax.set_ylabel("bulk D_y / kernel moment (1)")
    ax.legend(fontsize=6, ncol=2)
    return save(fig, folder, "inset_D"), CAPTIONS["inset_D"]


def plot_structure(res, folder: Path, w_pick: float) -> list:
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(15, 4), sharey=True)
    spec = [("solid_fraction", "φ (1)"), ("V_x", "V_x / √(g d) (1)"), ("S", "nematic order S (1)"),
            ("director_angle", "director angle to x (degrees)")]
    top = 0.0
    for z, an in res.analyses.items():
        prof = read_profiles(an.main.out)
        top = max(top, layer_top(prof) / an.d)
        w = min(an.main.widths, key=lambda x: abs(x / an.d - w_pick))
        cols = prof[w]
        for ax, (c, lab) in zip(axes, spec):
            scale = 1 / math.sqrt(an.d) if c == "V_x" else 1.0  # g = 1 in the scenes
            pts = [(v * scale, y / an.d) for y, v in zip(cols["y"], cols[c]) if v is not None]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], label=f"ζ = {z:g}")
            ax.set_xlabel(lab)
    axes[0].set_ylabel("y / d (1)")
    axes[0].set_ylim(0, top + 1)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    first = (save(fig, folder, "structure"),
             f"Profiles at w = {w_pick:g} d (segment mass): solid fraction, velocity, the nematic "
             "order S (largest eigenvalue of Q) and the director's angle to the flow; where S is "
             "small (near-spheres) the director is not defined and its angle is noise.")
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for z, an in res.analyses.items():
        with (an.main.out / "orientation.csv").open() as f:
            reader = csv.reader(f)
            next(reader)
            rows = [[float(c) for c in r] for r in reader if r]
        ax.plot([(r[0] + r[1]) / 2 for r in rows], [r[2] for r in rows], label=f"ζ = {z:g}")
    ax.set_xlabel("angle of the rod's x–y projection to x (degrees)")
    ax.set_ylabel("probability density (1/degree)")
    ax.legend(fontsize=8)
    second = (save(fig, folder, "orientation"),
              "The distribution of the angle of each rod's projection on the x–y plane to the "
              "flow direction, over the layer and the averaging window.")
    return [first, second]
