//! chute's transient truncation (the later of MSER-5 and the maximum effective sample size)
//! against the standard tools of molecular
//! simulation on the same series: pymbar's `detect_equilibration` (maximum effective sample
//! size) and red-molsim's `detect_equilibration_window` (minimum squared standard error),
//! through scripts/equilibration_tools.py. `bash scripts/test` installs both.

use std::process::Command;

use chute_regime::stats::{block_length, block_mean, correlation_samples};
use chute_regime::testing;
use chute_regime::transient::truncation;
use serde_json::Value;

const SCRIPT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../scripts/equilibration_tools.py"
);
const N: usize = 4_000;

fn with(noise: &[f64], f: impl Fn(f64) -> f64) -> Vec<f64> {
    noise
        .iter()
        .enumerate()
        .map(|(k, e)| f(k as f64) + e)
        .collect()
}

/// The synthetic series, by name: whether each has reached a plateau within its first half.
fn series() -> Vec<(&'static str, bool, Vec<f64>)> {
    let e = |seed| testing::ar1(N, 0.7, seed);
    vec![
        (
            "approach_T400_noise5%",
            true,
            with(&e(1), |k| 20.0 * (1.0 - (-k / 400.0).exp()))
                .iter()
                .map(|x| x / 20.0)
                .collect(),
        ),
        (
            "approach_T200_noise10%",
            true,
            with(&e(2), |k| 10.0 * (1.0 - (-k / 200.0).exp()))
                .iter()
                .map(|x| x / 10.0)
                .collect(),
        ),
        (
            "approach_T50",
            true,
            with(&e(3), |k| 1.0 + 10.0 * (-k / 50.0).exp()),
        ),
        ("plateau_only", true, with(&e(4), |_| 3.0)),
        ("white_noise", true, testing::ar1(N, 0.0, 5)),
        (
            "step_at_1500",
            true,
            with(&e(6), |k| if k < 1_500.0 { 20.0 } else { 0.0 }),
        ),
        ("slow_linear_drift", false, with(&e(7), |k| k / 400.0)),
    ]
}

/// Runs the tools on every series; a missing python3 or module fails with the fix.
fn tools(series: &[(&str, bool, Vec<f64>)]) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("series.json");
    let map: serde_json::Map<String, Value> = series
        .iter()
        .map(|(name, _, x)| (name.to_string(), serde_json::json!(x)))
        .collect();
    std::fs::write(&path, serde_json::to_vec(&map).unwrap()).unwrap();
    let out = Command::new("python3")
        .arg(SCRIPT)
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); run `bash scripts/test`, which installs python3, pymbar and red-molsim"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("ModuleNotFoundError"),
        "python3 lacks pymbar or red-molsim; run `bash scripts/test`, which installs them:\n{stderr}"
    );
    assert!(
        out.status.success(),
        "equilibration_tools.py failed:\n{stderr}"
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// The mean of `x[from..]` with its standard error over blocks of 5 correlation times.
fn mean_after(x: &[f64], from: usize) -> chute_formats::Estimate {
    let rest = &x[from..];
    block_mean(rest, block_length(correlation_samples(rest)))
}

#[test]
fn truncation_agrees_with_pymbar_and_red_molsim() {
    // Agreement: within one statistical inefficiency g = 2τ (pymbar's, at its cut) or 5 % of
    // the series, whichever is larger — the resolution of any truncation rule on correlated
    // noise — or, where the criteria are flat over a longer stretch, means after the cuts
    // that agree within their standard error. A series that drifts to its end has no plateau: chute refuses it (None), and the
    // tools put their cut in its second half, where no rule's cut means stationarity.
    let all = series();
    let found = tools(&all);
    let mut table = String::from("series            chute   pymbar  red_min_sse  g\n");
    for (name, plateau, x) in &all {
        let theirs = &found[*name];
        let pymbar = theirs["pymbar"].as_u64().unwrap() as usize;
        let red = theirs["red_min_sse"].as_u64().unwrap() as usize;
        let g = theirs["pymbar_g"].as_f64().unwrap();
        let ours = truncation(x);
        table += &format!("{name:<24} {ours:?} {pymbar} {red} {g:.2}\n");
        if !plateau {
            assert_eq!(ours, None, "{name}: chute should refuse\n{table}");
            assert!(
                pymbar > N / 2 && red > N / 2,
                "{name}: the tools cut early\n{table}"
            );
            continue;
        }
        let ours = ours.unwrap_or_else(|| panic!("{name}: chute found no plateau\n{table}"));
        let allowed = g.max(0.05 * N as f64) as usize;
        for (tool, t0) in [("pymbar", pymbar), ("red_min_sse", red)] {
            // Where the cuts lie further apart, the rules disagree inside a flat stretch of
            // their criteria; that matters only if it moves the plateau estimate. The means
            // after the two cuts then agree within the later one's standard error.
            let (a, b) = (mean_after(x, ours), mean_after(x, t0));
            let close = (a.value - b.value).abs() <= a.error.max(b.error);
            assert!(
                ours.abs_diff(t0) <= allowed || close,
                "{name}: chute {ours} against {tool} {t0} (allowed {allowed}; means {a:?} and {b:?})\n{table}"
            );
        }
    }
    eprintln!("{table}");
}
