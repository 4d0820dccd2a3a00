//! Scene files: errors name the key, the value and the line; the Table 1 scenes give the
//! paper's particle counts and masses.

use chute_sim::config::{count_from_total_mass, ConfigError, RunConfig, RunLength, DEFAULT_SCENE};
use chute_sim::scene::Shape;

fn scenes_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes")
}

fn error_of(text: &str) -> ConfigError {
    RunConfig::parse("test.toml", text, None).expect_err("scene should be refused")
}

/// The default scene with `from` replaced by `to` (which must occur once).
fn edited(from: &str, to: &str) -> String {
    assert_eq!(DEFAULT_SCENE.matches(from).count(), 1, "{from}");
    DEFAULT_SCENE.replace(from, to)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect(needle) + 1
}

#[test]
fn unknown_key_is_named_with_its_line() {
    let text = edited("e_n = 0.88", "e_n = 0.88\nrestitution = 0.9");
    let e = error_of(&text);
    let shown = e.to_string();
    assert!(shown.contains("restitution"), "{shown}");
    assert_eq!(e.line, Some(line_of(&text, "restitution")), "{shown}");
    assert!(shown.starts_with(&format!("test.toml:{}", line_of(&text, "restitution"))));
}

#[test]
fn out_of_range_value_names_key_value_and_line() {
    let text = edited("e_n = 0.88", "e_n = 1.5");
    let e = error_of(&text);
    assert_eq!(e.key, "contact.e_n");
    assert_eq!(e.line, Some(line_of(&text, "e_n = 1.5")));
    assert!(e.message.contains("1.5"), "{e}");

    let text = edited("inclination_deg = 32.0", "inclination_deg = 95.0");
    let e = error_of(&text);
    assert_eq!(
        (e.key.as_str(), e.line),
        ("inclination_deg", Some(line_of(&text, "95.0")))
    );

    let text = edited("kind = \"slab\"", "kind = \"settled\"\ncoverage = 0.95");
    let e = error_of(&text);
    assert_eq!(
        (e.key.as_str(), e.line),
        ("base.coverage", Some(line_of(&text, "0.95")))
    );
}

#[test]
fn wrong_type_and_conflicting_keys_are_refused() {
    let text = edited("count = 500", "count = \"many\"");
    let e = error_of(&text);
    assert_eq!(e.line, Some(line_of(&text, "\"many\"")), "{e}");

    let text = edited("count = 500", "count = 500\ntotal_mass = 100.0");
    let e = error_of(&text);
    assert_eq!(e.key, "particles.total_mass", "{e}");
    assert_eq!(e.line, Some(line_of(&text, "total_mass")));

    let text = edited("particle_interval = 0.25", "particle_interval = 0.1");
    let e = error_of(&text);
    assert_eq!(e.key, "output.contact_interval", "{e}");
    assert!(e.message.contains("multiple"), "{e}");

    let text = edited(
        "backend = \"auto\"",
        "backend = \"cpu\"\nprecision = \"f32\"",
    );
    assert_eq!(error_of(&text).key, "run.precision");

    let text = edited("backend = \"auto\"", "backend = \"tpu\"");
    assert_eq!(error_of(&text).line, Some(line_of(&text, "tpu")));
}

#[test]
fn until_steady_keys_are_checked() {
    // A fixed length does not apply to a run that stops when steady.
    let text = edited(
        "max_duration = 120.0",
        "max_duration = 120.0\nduration = 10.0",
    );
    let e = error_of(&text);
    assert_eq!(
        (e.key.as_str(), e.line),
        ("run.duration", Some(line_of(&text, "duration = 10")))
    );
    // The averaged flow is judged over at least one window.
    let text = edited(
        "max_duration = 120.0",
        "max_duration = 120.0\naverage_duration = 5.0",
    );
    let e = error_of(&text);
    assert_eq!(e.key, "run.average_duration", "{e}");
    // Steady-only keys without until = "steady".
    let text = edited(
        "until = \"steady\"\nmax_duration = 120.0",
        "duration = 10.0\naverage_duration = 5.0",
    );
    assert_eq!(error_of(&text).key, "run.average_duration");
    let text = edited(
        "max_duration = 120.0",
        "max_duration = 120.0\nsteady_tolerance = 1.5",
    );
    assert_eq!(error_of(&text).key, "run.steady_tolerance");
    let text = edited("drift_tolerance = 0.05", "drift_tolerance = 0.0");
    let e = error_of(&text);
    assert_eq!(
        (e.key.as_str(), e.line),
        (
            "run.drift_tolerance",
            Some(line_of(&text, "drift_tolerance = 0.0"))
        )
    );
    // The default scene's own: windows of 80 √(l/g), the average as long, 1 %, 5 %.
    let c = RunConfig::parse("d", DEFAULT_SCENE, None).unwrap();
    assert!((c.monitor.window - 80.0 * 0.125f64.sqrt()).abs() < 1e-3);
    assert_eq!(c.monitor.average_duration, Some(c.monitor.window));
    assert_eq!(c.monitor.tolerance, 0.01);
    assert_eq!(c.monitor.drift_tolerance, 0.05);
    assert_eq!(c.steps, (120.0 / c.physics.dt).round() as u64);
    // The defaults without those keys: a window of 40 √(l/g), 1 %, 2 % per window.
    let text = edited("window = 28.284\ndrift_tolerance = 0.05\n", "");
    let c = RunConfig::parse("d", &text, None).unwrap();
    assert!((c.monitor.window - 40.0 * 0.125f64.sqrt()).abs() < 1e-12);
    assert_eq!(c.monitor.tolerance, 0.01);
    assert_eq!(c.monitor.drift_tolerance, 0.02);
}

#[test]
fn derived_values_follow_the_contact_law() {
    let c = RunConfig::parse("default", DEFAULT_SCENE, None).unwrap();
    let m = c.shape().mass();
    // k_n = K m g / l with K = 2e5.
    assert!((c.physics.contact.k_n / (2e5 * m / 0.125) - 1.0).abs() < 1e-12);
    // model.md §3: with k_n = 2e5 m g / l, t_c ≈ 4.97e-3 sqrt(l/g) for every ζ.
    let tc_scaled = c.physics.contact_time() / 0.125f64.sqrt();
    assert!((tc_scaled - 4.97e-3).abs() < 0.01e-3, "{tc_scaled}");
    // γ_n = −2 ln e_n / t_c; Δt = t_c/50.
    assert!(
        (c.physics.contact.gamma_n * c.physics.contact_time() + 2.0 * 0.88f64.ln()).abs() < 1e-12
    );
    assert!((c.physics.dt - c.physics.contact_time() / 50.0).abs() < 1e-18);
    // Overrides: --steps and --duration replace the file's run length.
    let s = RunConfig::parse("d", DEFAULT_SCENE, Some(RunLength::Steps(42))).unwrap();
    assert_eq!(s.steps, 42);
    let d = RunConfig::parse("d", DEFAULT_SCENE, Some(RunLength::Duration(1.0))).unwrap();
    assert_eq!(d.steps, (1.0 / d.physics.dt).round() as u64);
}

#[test]
fn table1_counts_and_masses() {
    let expected = [
        ("1.01", 5664),
        ("1.3", 8448),
        ("1.5", 10752),
        ("2.0", 17824),
        ("2.5", 26784),
        ("3.0", 37632),
    ];
    for (zeta, count) in expected {
        // The count rule alone.
        let shape = Shape::from_aspect_ratio(0.125, zeta.parse().unwrap(), 2500.0);
        assert_eq!(
            count_from_total_mass(1.425e4, shape.mass()),
            Some(count),
            "ζ = {zeta}"
        );
        // The scene file.
        let path = scenes_dir().join(format!("table1/zeta-{zeta}.toml"));
        let text = std::fs::read_to_string(&path).unwrap();
        let c = RunConfig::parse(&path.display().to_string(), &text, None).unwrap();
        assert_eq!(c.count, count, "{}", path.display());
        let total = c.count as f64 * c.shape().mass();
        // model.md §2: N_p m is 1.424–1.427 × 10⁴ for all six.
        assert!(
            (1.424e4..1.427e4).contains(&total),
            "ζ = {zeta}: N_p m = {total}"
        );
        assert!((c.physics.box_size / 0.125 - glam::DVec3::new(16.0, 32.0, 16.0)).length() < 1e-12);
        // The paper's base: spheres of radius l/2, 385 under 16l × 16l.
        assert_eq!(c.base.radius, 0.0625);
        assert_eq!(c.base.count, 385);

        // The reduced scene: same ζ, the default scene's mass per base area (18.41 per l²,
        // the count rounded to a whole rod: within 0.2 % for ~400 rods), a cell at least
        // 8 rod diameters and 4 lengths wide.
        let path = scenes_dir().join(format!("reduced/zeta-{zeta}.toml"));
        let text = std::fs::read_to_string(&path).unwrap();
        let r = RunConfig::parse(&path.display().to_string(), &text, None).unwrap();
        assert_eq!(r.shape().aspect_ratio(), c.shape().aspect_ratio());
        let per_l2 = r.count as f64 * r.shape().mass()
            / (r.physics.box_size.x * r.physics.box_size.z)
            * 0.125f64.powi(2);
        assert!(
            (per_l2 / 18.41 - 1.0).abs() < 2e-3,
            "ζ = {zeta}: {per_l2} per l²"
        );
        let diameter = 2.0 * r.shape().radius;
        assert!(
            r.physics.box_size.x.min(r.physics.box_size.z) >= (8.0 * diameter).max(0.5) - 1e-12,
            "ζ = {zeta}"
        );
        assert!(
            r.physics.box_size.x < c.physics.box_size.x
                && r.physics.box_size.y == c.physics.box_size.y
        );
    }
}

#[test]
fn precision_picks_the_engine_under_auto() {
    use chute_sim::config::Backend;
    let under_auto = |precision: &str| {
        let to = format!("backend = \"auto\"\nprecision = \"{precision}\"");
        let text = edited("backend = \"auto\"", &to);
        RunConfig::parse("p", &text, None).unwrap().backend
    };
    assert_eq!(under_auto("f64"), Backend::Cpu);
    assert_eq!(under_auto("f32"), Backend::Gpu);
    let plain = RunConfig::parse("p", DEFAULT_SCENE, None).unwrap();
    assert_eq!(plain.backend, Backend::Auto);
}
