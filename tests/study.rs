//! The study's pipeline end to end on a tiny scene (issue: the paper's study): `scripts/study.py`
//! with the tiny chute as its only ζ at an arresting and a steady angle, which runs
//! `chute-sim sweep` per point, the flowing angle again with two more seeds, `chute-sim judge`
//! of the three together, and `chute-cg` over their common stretch and its blocks.
//! The Artoni–Richard kinetic stress T^k_xx = σ^k_xx − ρ D_y (∂_y V_x)² must not depend on the
//! CG width the way σ^k_xx does (model.md §5), and the claims table must hold the numbers of
//! the study's own outputs.
//!
//! The full study's quick mode (about 15 minutes on two cores) is the ignored test below:
//! `cargo test --release -p chute-e2e --test study -- --ignored`.

use chute_formats::testing::assert_success;
use std::path::Path;
use std::process::Command;

use chute_e2e::{program, repository};

fn verdicts(table: &Path) -> Vec<(String, String)> {
    let text = std::fs::read_to_string(table).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (name, verdict) = (col("name"), col("verdict"));
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            (cells[name].to_string(), cells[verdict].to_string())
        })
        .collect()
}

/// profiles.csv of a chute-cg folder: the header's column names (units dropped) and rows.
fn profiles(folder: &Path) -> (Vec<String>, Vec<Vec<Option<f64>>>) {
    let text = std::fs::read_to_string(folder.join("profiles.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',');
    let names = header
        .map(|h| h.split(' ').next().unwrap().to_string())
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|c| c.parse().ok()).collect())
        .collect();
    (names, rows)
}

/// The bulk mean of `column` at every width of a profile folder, computed here from the
/// CSV alone: the bulk is the heights holding the middle half of the mass at the smallest
/// width (docs/study-howto.md), the mean is over the grid points in it.
fn bulk_means(folder: &Path, column: &str) -> Vec<(f64, f64)> {
    let (names, rows) = profiles(folder);
    let col = |name: &str| names.iter().position(|h| h == name).unwrap();
    let (w, y, rho, c) = (col("w"), col("y"), col("rho"), col(column));
    let mut widths: Vec<f64> = rows.iter().map(|r| r[w].unwrap()).collect();
    widths.dedup();
    let of = |width: f64| rows.iter().filter(move |r| r[w] == Some(width));
    let total: f64 = of(widths[0]).map(|r| r[rho].unwrap_or(0.0)).sum();
    let (mut acc, mut lo, mut hi) = (0.0, None, None);
    for r in of(widths[0]) {
        acc += r[rho].unwrap_or(0.0);
        if lo.is_none() && acc >= 0.25 * total {
            lo = r[y];
        }
        if hi.is_none() && acc >= 0.75 * total {
            hi = r[y];
        }
    }
    let (lo, hi) = (lo.unwrap(), hi.unwrap());
    widths
        .iter()
        .map(|&width| {
            let vals: Vec<f64> = of(width)
                .filter(|r| (lo..=hi).contains(&r[y].unwrap()))
                .filter_map(|r| r[c])
                .collect();
            (width, vals.iter().sum::<f64>() / vals.len() as f64)
        })
        .collect()
}

fn relative_spread(values: &[f64]) -> f64 {
    let max = values.iter().cloned().fold(f64::MIN, f64::max);
    let min = values.iter().cloned().fold(f64::MAX, f64::min);
    (max - min) / (values.iter().sum::<f64>() / values.len() as f64)
}

#[test]
fn the_study_on_a_tiny_chute_finds_sigma_k_width_dependent_and_t_k_not_and_its_claims_are_its_outputs(
) {
    // scenes/tiny-steady.toml as the study's only ζ: 96 spheres (d = l = 0.125) in a 3l × 3l
    // cell, until steady to 2 % of g sin θ and 10 % drift per window; 20° arrests, 21° is
    // steady by t = 115 with 81 frames in its window. Its replicas run 180 time units each,
    // seed 1 again among them (its own run stopped early, steady by itself), from rest: the
    // transient of their mean must end in the first half.
    let dir = tempfile::tempdir().unwrap();
    let scenes = dir.path().join("scenes");
    std::fs::create_dir(&scenes).unwrap();
    std::fs::copy(
        repository().join("scenes/tiny-steady.toml"),
        scenes.join("zeta-1.0.toml"),
    )
    .unwrap();
    let work = dir.path().join("work");
    let output = Command::new("python3")
        .arg(repository().join("scripts/study.py"))
        .args(["--quick", "--zetas", "1.0", "--angles", "20,21"])
        .args(["--max-duration", "180", "--jobs", "2"])
        .arg("--scene-dir")
        .arg(&scenes)
        .arg("--work")
        .arg(&work)
        .env("CHUTE_SIM", program("chute-sim"))
        .env("CHUTE_CG", program("chute-cg"))
        .output()
        .unwrap();
    assert_success(&output);
    let point = |theta: &str| work.join(format!("points/zeta-1.0_theta-{theta}_map"));
    let verdict = |theta: &str| verdicts(&point(theta).join("sweep.csv"))[0].1.clone();
    assert_eq!(
        (verdict("20.0"), verdict("21.0")),
        ("arrested".into(), "steady".into())
    );
    // The flowing angle's replicas, judged together by chute-sim: the analysed flow.
    let judged: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("replicas/zeta-1.0_theta-21.0_map.json")).unwrap(),
    )
    .unwrap();
    let judged = &judged["judge"];
    assert_eq!(judged["regime"], "Steady", "{}", judged["detail"]);
    let seeds: Vec<u64> = judged["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds, [1, 2, 3]);
    assert!(
        judged["stretch"][1].as_f64().unwrap() > 179.0,
        "{}",
        judged["stretch"]
    );
    let report = std::fs::read_to_string(work.join("report/study.md")).unwrap();
    assert!(
        report.contains("| 1 | 21° | steady (3 seeds) | steady |"),
        "{report}"
    );
    // The evidence of the plateau, seed by seed: each seed's drift per window over the
    // common stretch, as the judge measured it, and the figure of their histories.
    for m in judged["members"].as_array().unwrap() {
        let drift = &m["statistics"]["plateau"]["velocity_drift"];
        let cell = format!(
            "{:+.1} ± {:.1} %",
            100.0 * drift["value"].as_f64().unwrap(),
            100.0 * drift["error"].as_f64().unwrap()
        );
        let row = format!("| 1 | 21° | {:.1}–", judged["stretch"][0].as_f64().unwrap());
        assert!(
            report.lines().any(|l| l.starts_with(&row)
                && l.contains(&format!("| {} |", m["seed"]))
                && l.contains(&cell)),
            "no plateau row of seed {} with {cell}:\n{report}",
            m["seed"]
        );
    }
    assert!(work.join("report/plateaus.png").exists());

    // The claims, as the study wrote them, against the same numbers computed here from
    // chute-cg's profiles of the analysed run (w = d/20 … d/2: the first four widths).
    let claims: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("report/claims.json")).unwrap())
            .unwrap();
    let claim = |start: &str| {
        claims
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["paper"].as_str().unwrap().starts_with(start))
            .unwrap_or_else(|| panic!("no claim {start}"))
            .clone()
    };
    let cg = work.join("cg/zeta-1.0_theta-21.0_map/segment-steady");
    let spread_of = |column: &str| {
        let means: Vec<f64> = bulk_means(&cg, column)[..4].iter().map(|m| m.1).collect();
        relative_spread(&means)
    };
    let (s_spread, t_spread) = (spread_of("sigma_k_xx"), spread_of("T_k_xx"));
    let claimed = |start: &str| claim(start)["numbers"]["1.0"]["spread"].as_f64().unwrap();
    // The same arithmetic on the same CSV: equal to round-off of the CSV's digits.
    assert!((claimed("Fig. 2") - s_spread).abs() <= 1e-9 * s_spread.abs().max(1.0));
    assert!((claimed("Fig. 3 (T^k)") - t_spread).abs() <= 1e-9 * t_spread.abs().max(1.0));
    assert!(report.contains(&format!("ζ = 1: {:.0} ± ", 100.0 * s_spread)));
    let ratio = claim("σ^k is generally")["numbers"]["1.0"]
        .as_f64()
        .unwrap();
    let (sk, sc) = (
        bulk_means(&cg, "sigma_k_xx")[2].1,
        bulk_means(&cg, "sigma_c_yy")[2].1,
    );
    assert!((ratio - sk / sc.abs()).abs() <= 1e-9 * ratio);

    // The physics: σ^k_xx depends on w, many times its own statistical error ...
    let s_error = claim("Fig. 2")["numbers"]["1.0"]["value_err"]
        .as_f64()
        .unwrap();
    eprintln!("σ^k_xx spread {s_spread} (error {s_error}), T^k_xx spread {t_spread}");
    assert!(
        s_spread > 3.0 * s_error,
        "σ^k_xx spread {s_spread} vs error {s_error}"
    );
    // ... and T^k_xx = σ^k_xx − ρ D_y (∂_y V_x)² removes most of it between w = d/20 and
    // d/2. In this 96-sphere layer the remainder is not always within the statistical
    // error: runs that differ at round-off gave 2.5 % (error 6 %) and 4.9 % (error 1.8 %)
    // against σ^k_xx's 73 % and 48 %. So the test asks for what every run has shown, with
    // a factor 2 of margin over the worst: below a fifth of σ^k_xx's spread. (Between those
    // widths, at w = d/4, this strongly layered layer's T^k_xx dips by half: V_x steps from
    // layer to layer, and the correction, an expansion to second order in w, overshoots
    // where the layers slide; docs/study-howto.md.)
    let ends = |column: &str| {
        let m = bulk_means(&cg, column);
        relative_spread(&[m[0].1, m[3].1])
    };
    let t_ends = ends("T_k_xx");
    assert!(
        t_ends < 0.2 * s_spread,
        "T^k_xx at d/20 and d/2 differ by {t_ends} vs σ^k_xx's spread {s_spread}"
    );
    // T^k_direct, the fluctuations about V at each mass element's own height, needs no
    // expansion: flat over every width.
    let direct = spread_of("T_k_direct_xx");
    assert!(
        direct < 0.2 * s_spread,
        "T^k_direct_xx spread {direct} vs σ^k_xx's {s_spread}"
    );
}

#[test]
#[ignore = "the study's quick mode: about 15 minutes on two cores"]
fn the_quick_study_writes_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let status = Command::new("python3")
        .arg(repository().join("scripts/study.py"))
        .args(["--quick", "--work", dir.path().to_str().unwrap()])
        .env("CHUTE_SIM", program("chute-sim"))
        .env("CHUTE_CG", program("chute-cg"))
        .status()
        .unwrap();
    assert!(status.success());
    let report = std::fs::read_to_string(dir.path().join("report/study.md")).unwrap();
    for section in [
        "## The paper's claims and what chute finds",
        "## 1. Regime map",
        "## 2. Kinetic stress against the CG width",
        "## 3. Structure",
        "## 4. Seeds",
        "steady (3 seeds)",
        "## 5. Cost",
    ] {
        assert!(report.contains(section), "study.md lacks {section}");
    }
    for pic in [
        "regime_map.png",
        "fig2_sigma_k_xx.png",
        "fig3_T_k_xx.png",
        "inset_D.png",
        "stress_orders.png",
        "mass_and_velocity.png",
    ] {
        assert!(dir.path().join("report").join(pic).exists(), "no {pic}");
    }
}
