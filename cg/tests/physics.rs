//! Coarse-graining checks with answers known in closed form (model.md §5), on frames in memory.

mod common;

use chute_cg::{
    FixedConvention, FramePair, GridSpec, Kernel, KineticDefinition, MassModel, Params, ProfileRow,
    Profiler, Profiles, WidthProfile,
};
use chute_formats::{Partner, WALL_END0};
use common::*;

fn profile(params: Params, header: &chute_formats::RunHeader, frames: &[FramePair]) -> Profiles {
    Profiler::new(params)
        .quiet(true)
        .run_frames(header, frames)
        .expect("profile run")
}

/// The default parameters with these widths on this grid.
fn on_grid(widths: Vec<f64>, grid: GridSpec) -> Params {
    Params {
        widths,
        grid,
        ..Params::default()
    }
}

/// The momentum balance: component `c` of the total stress (row-major) at each row is the
/// integral of `integrand` from that row up (trapezoid at spacing `h`), to `tolerance`.
/// Returns the number of rows checked.
fn assert_balance(
    rows: &[ProfileRow],
    integrand: &[f64],
    h: f64,
    c: usize,
    tolerance: f64,
) -> usize {
    for (k, row) in rows.iter().enumerate() {
        let from_above = trapezoid(&integrand[k..], h);
        let sigma = row.total_stress.unwrap()[c];
        assert!(
            (sigma - from_above).abs() < tolerance,
            "y {}: σ[{c}] {sigma} vs ∫ of the load above {from_above}",
            row.y
        );
    }
    rows.len()
}

/// A grid from `y_min` to `y_max` at `spacing`.
fn grid(y_min: f64, y_max: f64, spacing: f64) -> GridSpec {
    GridSpec {
        y_min: Some(y_min),
        y_max: Some(y_max),
        spacing: Some(spacing),
        count: None,
    }
}

/// `count` frames of `n` particles at rest, uniform over the unit box in x, z and over
/// 1 ≤ y ≤ 2.
fn resting_slab(rng: &mut Rng, n: usize, count: u64) -> Vec<FramePair> {
    (0..count)
        .map(|f| {
            pair(frame(
                f,
                uniform_positions(rng, n, 1.0, 2.0),
                vec![[0.0; 3]; n],
            ))
        })
        .collect()
}

/// The density of `profile` integrated over y (trapezoid on its grid) and over the box's
/// area, against `total_mass` to `tolerance` relative.
fn assert_mass(profile: &WidthProfile, area: f64, total_mass: f64, tolerance: f64) {
    let rho: Vec<f64> = profile.rows.iter().map(|r| r.density).collect();
    let mass = trapezoid(&rho, profile.grid.spacing) * area;
    assert!(
        (mass / total_mass - 1.0).abs() < tolerance,
        "w = {}: mass {mass} vs {total_mass}",
        profile.width
    );
}

/// Random positions uniform in x, z over the unit box and in y over [y_low, y_high].
fn uniform_positions(rng: &mut Rng, n: usize, y_low: f64, y_high: f64) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| {
            [
                rng.uniform() as f32,
                (y_low + (y_high - y_low) * rng.uniform()) as f32,
                rng.uniform() as f32,
            ]
        })
        .collect()
}

#[test]
fn uniform_slab_conserves_mass_and_is_flat_inside() {
    let n = 4000;
    let frames_count = 10;
    let header = header(n, 0.01, 0.0, [1.0, 3.0, 1.0]);
    let mut rng = Rng::new(1);
    let frames = resting_slab(&mut rng, n, frames_count);
    let widths = vec![0.02, 0.1];
    let params = on_grid(widths.clone(), grid(0.0, 3.0, 0.002));
    let p = profile(params, &header, &frames);
    let total_mass = n as f64 * header.species[0].mass;
    let height = 1.0;
    for profile in &p.widths {
        // Trapezoid on the grid: the kernel's truncation jumps cost at most
        // φ(cw)·h per particle, i.e. 0.011·h/(2.5 w) ≤ 5e-4 relative for h = 0.002,
        // w = 0.02, and they average out over random offsets.
        assert_mass(profile, p.area, total_mass, 5e-4);
        // Inside (3w away from the faces) ρ = M/(A H). Its relative noise at one point is
        // sqrt(H / (N F 2√π w)) (kernel estimate of a Poisson density): 5σ tolerance.
        let expected = total_mass / (p.area * height);
        let sigma = (height
            / ((n as u64 * frames_count) as f64
                * 2.0
                * std::f64::consts::PI.sqrt()
                * profile.width))
            .sqrt();
        for row in &profile.rows {
            if row.y > 1.0 + 3.0 * profile.width && row.y < 2.0 - 3.0 * profile.width {
                assert!(
                    (row.density / expected - 1.0).abs() < 5.0 * sigma,
                    "w = {} y = {}: ρ = {} vs {expected}",
                    profile.width,
                    row.y,
                    row.density
                );
                let solid = row.density / 2500.0;
                assert!((row.solid_fraction - solid).abs() < 1e-12 * solid.max(1.0));
            }
        }
    }
}

/// Shear flow V_x = γ̇ y with Gaussian velocity noise of variance T, uniform density.
fn shear_frames(
    n: usize,
    frames: u64,
    shear_rate: f64,
    temperature: f64,
    seed: u64,
) -> Vec<FramePair> {
    let mut rng = Rng::new(seed);
    (0..frames)
        .map(|f| {
            let positions = uniform_positions(&mut rng, n, 0.0, 4.0);
            let velocities = positions
                .iter()
                .map(|p| {
                    let s = temperature.sqrt();
                    [
                        (shear_rate * p[1] as f64 + s * rng.normal()) as f32,
                        (s * rng.normal()) as f32,
                        (s * rng.normal()) as f32,
                    ]
                })
                .collect();
            pair(frame(f, positions, velocities))
        })
        .collect()
}

#[test]
fn linear_shear_gives_scale_free_kinetic_stress() {
    let (n, frames_count) = (5000, 100);
    let (shear_rate, temperature) = (1.0, 0.01);
    let header = header(n, 0.01, 0.0, [1.0, 4.0, 1.0]);
    let frames = shear_frames(n, frames_count, shear_rate, temperature, 2);
    let params = on_grid(vec![0.05, 0.2], grid(0.0, 4.0, 0.02));
    let p = profile(params, &header, &frames);
    let samples = (n as u64 * frames_count) as f64;
    for profile in &p.widths {
        let kernel = Kernel::new(profile.width, 3.0, p.area);
        let moment = kernel.second_moment();
        assert!((moment / profile.width.powi(2) - 0.9733).abs() < 1e-4);
        // Effective samples under one kernel: (Σφ)²/Σφ² = (N F / H) 2√π w. A variance
        // estimate from N_eff samples has relative error sqrt(2/N_eff); 4σ tolerances.
        let effective = samples / 4.0 * 2.0 * std::f64::consts::PI.sqrt() * profile.width;
        let relative = (2.0 / effective).sqrt();
        let xx_scale = temperature + shear_rate * shear_rate * moment;
        let mut checked = 0;
        for row in &profile.rows {
            if row.y < 1.5 || row.y > 2.5 {
                continue;
            }
            checked += 1;
            let rho = row.density;
            let sk = row.kinetic_stress.expect("σ^k defined");
            let tk = row.scale_free_kinetic_stress.expect("T^k defined");
            let direct = row.direct_kinetic_stress.expect("T^k_direct defined");
            let spread = row.spread.expect("D defined");
            let gradient = row.velocity_gradient.expect("∂V defined")[0];
            let near = |name: &str, value: f64, expected: f64, tolerance: f64| {
                assert!(
                    (value - expected).abs() < tolerance,
                    "w {} y {}: {name} = {value} vs {expected}",
                    profile.width,
                    row.y
                );
            };
            near(
                "σ^k_zz/ρ",
                sk[5] / rho,
                temperature,
                4.0 * relative * temperature,
            );
            let xx = spread[1] * shear_rate.powi(2) + temperature;
            near("σ^k_xx/ρ", sk[0] / rho, xx, 4.0 * relative * xx_scale);
            near(
                "T^k_xx/ρ",
                tk[0] / rho,
                temperature,
                4.0 * relative * xx_scale,
            );
            // (y − y_i)² of samples under the kernel has relative spread sqrt(2).
            near("D_y/moment", spread[1] / moment, 1.0, 4.0 * relative);
            assert_eq!(spread[0], profile.width.powi(2));
            // The gradient estimate's noise is ~ sqrt(xx_scale / N_eff) / w (here ≤ 1%):
            // the 0.1% check on noise-free data is the next test.
            assert!(
                (gradient / shear_rate - 1.0).abs()
                    < 4.0 * (xx_scale / effective).sqrt() / profile.width
            );
            // T^k_direct and σ^k − T^γ estimate the same ρT from the same samples.
            assert!(
                (direct[0] - tk[0]).abs() / rho < 4.0 * relative * xx_scale,
                "w {} y {}: T^k_direct_xx/ρ = {} vs {}",
                profile.width,
                row.y,
                direct[0] / rho,
                tk[0] / rho
            );
            assert!((direct[5] / rho - temperature).abs() < 4.0 * relative * temperature);
        }
        assert!(checked > 40);
    }
}

#[test]
fn velocity_gradient_of_linear_shear_is_exact_to_a_thousandth() {
    // Particles on a fine y lattice (spacing h ≪ w) shifted by a random offset per frame:
    // the kernel sums are then unbiased Riemann sums with little noise, and any error left
    // is the estimator's. Without the truncation correction it would be 2.7% low.
    let shear_rate = 3.0;
    let (layers, h) = (400, 0.005);
    let header = header(layers, 0.001, 0.0, [1.0, 2.0, 1.0]);
    let mut rng = Rng::new(3);
    let frames: Vec<FramePair> = (0..40)
        .map(|f| {
            let shift = rng.uniform() * h;
            let positions: Vec<[f32; 3]> = (0..layers)
                .map(|k| [rng.uniform() as f32, (k as f64 * h + shift) as f32, 0.5])
                .collect();
            let velocities = positions
                .iter()
                .map(|p| [(shear_rate * p[1] as f64) as f32, 0.0, 0.0])
                .collect();
            pair(frame(f, positions, velocities))
        })
        .collect();
    let params = Params {
        direct_pass: false,
        ..on_grid(vec![0.05, 0.2], grid(0.0, 2.0, 0.01))
    };
    let p = profile(params, &header, &frames);
    for profile in &p.widths {
        for row in profile.rows.iter().filter(|r| r.y > 0.8 && r.y < 1.2) {
            let gradient = row.velocity_gradient.unwrap()[0];
            assert!(
                (gradient / shear_rate - 1.0).abs() < 1e-3,
                "w {} y {}: ∂V_x = {gradient}",
                profile.width,
                row.y
            );
            // The velocity itself is the local γ̇ y.
            let v = row.velocity.unwrap()[0];
            assert!((v / (shear_rate * row.y) - 1.0).abs() < 1e-3);
        }
    }
}

/// A vertical column of `count` spheres of diameter `d` resting on what `support` names
/// (the wall, or a base sphere centred at y = 0), under gravity (0, −g, 0).
fn static_column(
    count: usize,
    d: f64,
    on_base: bool,
) -> (chute_formats::RunHeader, Vec<FramePair>) {
    inclined_column(count, d, on_base, 0.0)
}

/// The column under gravity g (sin θ, −cos θ, 0): every contact holds the full weight
/// vector of the spheres above it (friction carries the down-slope part).
fn inclined_column(
    count: usize,
    d: f64,
    on_base: bool,
    inclination_deg: f64,
) -> (chute_formats::RunHeader, Vec<FramePair>) {
    let mut header = header(count, 0.5 * d, 0.0, [1.0, 2.0, 1.0]);
    let theta = inclination_deg.to_radians();
    header.inclination_deg = inclination_deg;
    header.gravity = [theta.sin(), -theta.cos(), 0.0];
    let m = header.species[0].mass;
    let bottom = if on_base { d } else { 0.5 * d };
    if on_base {
        header.base.centres = vec![[0.5, 0.0, 0.5]];
        header.base.radii = vec![0.5 * d as f32];
    }
    let positions: Vec<[f32; 3]> = (0..count)
        .map(|k| [0.5, (bottom + k as f64 * d) as f32, 0.5])
        .collect();
    // Force on sphere k from below: minus the weight of spheres k .. count − 1.
    let support = |above: usize| {
        let w = above as f64 * m;
        [(-w * theta.sin()) as f32, (w * theta.cos()) as f32, 0.0]
    };
    let mut list = Vec::new();
    for k in 1..count {
        list.push((
            k as u32,
            (k - 1) as u32,
            support(count - k),
            [0.5, (bottom + (k as f64 - 0.5) * d) as f32, 0.5],
        ));
    }
    let (partner, point_y) = if on_base {
        (Partner::Base(0).encode(), 0.5 * d)
    } else {
        (WALL_END0, 0.0)
    };
    list.push((0, partner, support(count), [0.5, point_y as f32, 0.5]));
    let n = positions.len();
    let frames = vec![FramePair {
        particles: frame(0, positions, vec![[0.0; 3]; n]),
        contacts: Some(contacts(0, &list)),
    }];
    (header, frames)
}

#[test]
fn inclined_static_column_has_stress_ratio_tan_theta_and_balances_in_x() {
    let (count, d, theta) = (8, 0.1, 24.0f64);
    let (header, frames) = inclined_column(count, d, false, theta);
    let w = 0.004;
    let p = profile(
        Params {
            direct_pass: false,
            ..on_grid(vec![w], grid(-0.05, 1.0, w / 20.0))
        },
        &header,
        &frames,
    );
    let rows = &p.widths[0].rows;
    let total = count as f64 * header.species[0].mass / p.area;
    let mut checked = 0;
    for row in rows {
        let sigma = row.total_stress.unwrap();
        if sigma[4] > 0.05 * total {
            // Same f32 forces in both components: the ratio holds to ~1e-6.
            assert!(
                ((sigma[1] / sigma[4]).abs() - theta.to_radians().tan()).abs() < 1e-5,
                "y {}: σ_xy/σ_yy = {}",
                row.y,
                sigma[1] / sigma[4]
            );
            // σ_xy = −g_x ∫_y^∞ ρ: negative down-slope shear.
            assert!(sigma[1] < 0.0);
            checked += 1;
        }
    }
    assert!(checked > 100);
    // x momentum balance σ_xy(y) = ∫_y^∞ (−ρ g_x − IFD_x), trapezoid tolerance as for y.
    let g_x = header.gravity[0];
    let h = p.widths[0].grid.spacing;
    let integrand: Vec<f64> = rows
        .iter()
        .map(|r| -r.density * g_x - r.base_force_density.unwrap()[0])
        .collect();
    assert_balance(rows, &integrand, h, 1, 2e-3 * total);
}

#[test]
fn static_column_carries_the_weight_above_and_balances_at_the_base() {
    let (count, d) = (10, 0.1);
    let (header, frames) = static_column(count, d, false);
    let m = header.species[0].mass;
    let w = 0.004;
    let params = on_grid(vec![w], grid(-0.05, 1.2, w / 20.0));
    let p = profile(params, &header, &frames);
    let rows = &p.widths[0].rows;
    let area = p.area;
    // Between centres (3w away from every centre) σ^c_yy is the weight of the spheres above
    // per area, exactly (f32 forces: 1e-6 relative).
    for row in rows {
        let above = (0..count).filter(|&k| (0.5 + k as f64) * d > row.y).count();
        let nearest_centre = (0..count)
            .map(|k| ((0.5 + k as f64) * d - row.y).abs())
            .fold(f64::INFINITY, f64::min);
        if nearest_centre > 3.0 * w && row.y > 3.0 * w {
            let expected = above as f64 * m / area;
            let sigma = row.contact_stress.unwrap();
            assert!(
                (sigma[4] - expected).abs() <= 1e-6 * (count as f64 * m / area),
                "y {}: σ_yy = {} vs {expected}",
                row.y,
                sigma[4]
            );
            // No shear and no horizontal branches here.
            assert_eq!(sigma[1], 0.0);
            assert_eq!(sigma[0], 0.0);
        }
    }
    // Momentum balance ∂_y σ_yy = ρ g_y + IFD_y integrated from the top:
    // σ_yy(y) = ∫_y^∞ (−ρ g_y − IFD_y). Trapezoid error on the kernels' truncation jumps
    // ≈ 0.011 h/(2.5 w) = 2e-4 of the weight per kernel: tolerance 2e-3 of the total.
    let total = count as f64 * m / area;
    let h = p.widths[0].grid.spacing;
    let integrand: Vec<f64> = rows
        .iter()
        .map(|r| r.density - r.base_force_density.unwrap()[1])
        .collect();
    let balance_checked = assert_balance(rows, &integrand, h, 4, 2e-3 * total);
    assert!(balance_checked > 100);
    // The base force density carries the whole weight.
    let base: Vec<f64> = rows
        .iter()
        .map(|r| r.base_force_density.unwrap()[1])
        .collect();
    assert!((trapezoid(&base, h) / total - 1.0).abs() < 2e-3);
}

#[test]
fn fixed_centre_convention_carries_the_stress_down_to_the_base_centre() {
    let (count, d) = (4, 0.1);
    let (header, frames) = static_column(count, d, true);
    let m = header.species[0].mass;
    let w = 0.004;
    let grid = grid(-0.05, 0.6, w / 10.0);
    let flowing = profile(on_grid(vec![w], grid), &header, &frames);
    let fixed = profile(
        Params {
            fixed: FixedConvention::FixedCentre,
            ..on_grid(vec![w], grid)
        },
        &header,
        &frames,
    );
    let total = count as f64 * m / flowing.area;
    // Between the base centre (y = 0) and its contact (y = d/2), 3w away from both.
    for (a, b) in flowing.widths[0].rows.iter().zip(&fixed.widths[0].rows) {
        if a.y > 3.0 * w && a.y < 0.5 * d - 3.0 * w {
            assert_eq!(a.contact_stress.unwrap()[4], 0.0);
            let s = b.contact_stress.unwrap()[4];
            assert!((s / total - 1.0).abs() < 1e-6, "y {}: {s}", a.y);
        }
        // Above the contact both conventions agree.
        if a.y > 0.5 * d + 3.0 * w {
            assert_eq!(a.contact_stress, b.contact_stress);
        }
    }
}

#[test]
fn level_contact_branch_uses_the_kernel_value() {
    // Two spheres side by side at the same height, pressed together along x with force F:
    // both branches are level (Δy = 0), so σ^c_xx(y) = F |x_i − x_j| φ(y − y_c) exactly.
    let mut header = header(2, 0.05, 0.0, [1.0, 1.0, 1.0]);
    header.periodic = [true, false, true];
    let force = 3.0f32;
    let positions = vec![[0.55f32, 0.5, 0.5], [0.45, 0.5, 0.5]];
    let frames = vec![FramePair {
        particles: frame(0, positions, vec![[0.0; 3]; 2]),
        contacts: Some(contacts(0, &[(0, 1, [force, 0.0, 0.0], [0.5, 0.5, 0.5])])),
    }];
    let w = 0.02;
    let p = profile(
        Params {
            direct_pass: false,
            ..on_grid(vec![w], grid(0.3, 0.7, 0.005))
        },
        &header,
        &frames,
    );
    let kernel = Kernel::new(w, 3.0, p.area);
    for row in &p.widths[0].rows {
        let expected = force as f64 * (0.55f32 - 0.45f32) as f64 * kernel.value(row.y - 0.5);
        let s = row.contact_stress.unwrap()[0];
        assert!(
            (s - expected).abs() <= 1e-12 * expected.abs().max(1.0),
            "y {}: {s} vs {expected}",
            row.y
        );
        assert!(s.is_finite());
    }
}

#[test]
fn contact_across_the_periodic_seam_matches_the_interior() {
    // The same inclined contact once in the interior and once straddling x = 0 / x = L_x.
    let header = header(2, 0.04, 0.0, [1.0, 1.0, 1.0]);
    let run = |xi: f32, xj: f32, xc: f32| {
        let frames = vec![FramePair {
            particles: frame(0, vec![[xi, 0.53, 0.5], [xj, 0.47, 0.5]], vec![[0.0; 3]; 2]),
            contacts: Some(contacts(0, &[(0, 1, [1.5, 2.0, 0.3], [xc, 0.5, 0.5])])),
        }];
        profile(
            Params {
                direct_pass: false,
                ..on_grid(vec![0.01, 0.05], grid(0.3, 0.7, 0.0025))
            },
            &header,
            &frames,
        )
    };
    let interior = run(0.54, 0.46, 0.5);
    let seam = run(0.04, 0.96, 0.0);
    let mut nonzero = 0;
    for (a, b) in interior.widths.iter().zip(&seam.widths) {
        for (ra, rb) in a.rows.iter().zip(&b.rows) {
            let (sa, sb) = (ra.contact_stress.unwrap(), rb.contact_stress.unwrap());
            for c in 0..9 {
                // Branch vectors differ only by f32 rounding of the coordinates (~1e-7).
                assert!(
                    (sa[c] - sb[c]).abs() <= 1e-5 * sa[c].abs().max(1e-3),
                    "y {} component {c}",
                    ra.y
                );
                if sa[c] != 0.0 {
                    nonzero += 1;
                }
            }
        }
    }
    assert!(nonzero > 100);
}

#[test]
fn segment_mode_spread_of_rods_along_y_adds_the_core_variance() {
    let (n, frames_count) = (3000, 40);
    let core = 0.12;
    let header = header(n, 0.02, core, [1.0, 3.0, 1.0]);
    let mut rng = Rng::new(5);
    let frames: Vec<FramePair> = (0..frames_count)
        .map(|f| {
            let mut pf = frame(
                f,
                uniform_positions(&mut rng, n, 0.5, 2.5),
                vec![[0.0; 3]; n],
            );
            pf.orientations = vec![AXIS_Y; n];
            pair(pf)
        })
        .collect();
    let w = 0.05;
    let grid = grid(0.0, 3.0, 0.01);
    let segment = profile(
        Params {
            mass_model: MassModel::Segment { elements: 4 },
            direct_pass: false,
            ..on_grid(vec![w], grid)
        },
        &header,
        &frames,
    );
    let point = profile(
        Params {
            direct_pass: false,
            ..on_grid(vec![w], grid)
        },
        &header,
        &frames,
    );
    let kernel = Kernel::new(w, 3.0, segment.area);
    // Gauss–Legendre elements reproduce the uniform core's variance L_c²/12 exactly.
    let expected = kernel.second_moment() + core * core / 12.0;
    // Noise: sqrt(2/N_eff) relative with N_eff ≈ (N F/H) 2√π (w² + L_c²/12)^½; 4σ.
    let effective = (n as u64 * frames_count) as f64 / 2.0
        * 2.0
        * std::f64::consts::PI.sqrt()
        * expected.sqrt();
    let relative = (2.0 / effective).sqrt();
    let mut checked = 0;
    for (s, p) in segment.widths[0].rows.iter().zip(&point.widths[0].rows) {
        if s.y > 1.0 && s.y < 2.0 {
            let d = s.spread.unwrap()[1];
            assert!(
                (d / expected - 1.0).abs() < 4.0 * relative,
                "y {}: D_y = {d} vs {expected}",
                s.y
            );
            let d_point = p.spread.unwrap()[1];
            assert!((d_point / kernel.second_moment() - 1.0).abs() < 4.0 * relative);
            // Rods along y: S = 1 and the director angle is 90°.
            assert!((s.nematic_order.unwrap() - 1.0).abs() < 1e-6);
            assert!((s.director_angle_deg.unwrap().abs() - 90.0).abs() < 1e-3);
            checked += 1;
        }
    }
    assert!(checked > 50);
    // All rods are at 90° (folded into [−90°, 90°): the first bin).
    let hist = &segment.orientation;
    assert!((hist.density_per_deg[0] * hist.bin_width_deg - 1.0).abs() < 1e-12);
}

#[test]
fn empty_bins_are_missing_and_extreme_widths_conserve_mass() {
    let n = 500;
    let header = header(n, 0.05, 0.0, [1.0, 2.0, 1.0]);
    let mut rng = Rng::new(6);
    let frames: Vec<FramePair> = (0..4)
        .map(|f| {
            let positions = uniform_positions(&mut rng, n, 0.2, 0.7);
            let velocities = (0..n).map(|_| [rng.normal() as f32, 0.0, 0.0]).collect();
            pair(frame(f, positions, velocities))
        })
        .collect();
    let total_mass = n as f64 * header.species[0].mass;
    // w far below the particle spacing (d = 0.1; w = 1e-3 < 1% of d), and w = 2 far above
    // the flow depth 0.5 (grid wide enough to hold the kernel's support).
    for (w, y_min, y_max, h) in [(0.0005, 0.0, 1.0, 0.00025), (2.0, -7.0, 8.0, 0.01)] {
        let p = profile(on_grid(vec![w], grid(y_min, y_max, h)), &header, &frames);
        let rows = &p.widths[0].rows;
        // h = w/2 for the narrow kernel: truncation-jump error ≤ 0.011·h/(2.5w) ≈ 2e-3 per
        // particle, averaging out over 2000 random offsets.
        assert_mass(&p.widths[0], p.area, total_mass, 2e-3);
        let mut missing = 0;
        for row in rows {
            let outside = row.y < 0.2 - 3.0 * w || row.y > 0.7 + 3.0 * w;
            if outside {
                assert_eq!(row.density, 0.0, "y {}", row.y);
            }
            if row.density == 0.0 {
                assert!(row.velocity.is_none() && row.velocity_gradient.is_none());
                assert!(row.spread.is_none() && row.order_tensor.is_none());
                assert!(row.nematic_order.is_none() && row.director_angle_deg.is_none());
                // No mass, no momentum flux.
                assert_eq!(row.kinetic_stress, Some([0.0; 6]));
                missing += 1;
            } else {
                let v = row.velocity.expect("V where ρ > 0");
                assert!(v.iter().all(|x| x.is_finite()));
            }
        }
        if w < 0.01 {
            // The narrow kernel leaves the grid outside the slab and gaps inside it empty.
            assert!(
                missing > rows.len() / 2 - rows.len() / 10,
                "{missing} of {}",
                rows.len()
            );
        }
    }
}

#[test]
fn frame_without_contacts_and_run_of_one_particle() {
    let header = header(1, 0.05, 0.0, [1.0, 1.0, 1.0]);
    let frames = vec![FramePair {
        particles: frame(0, vec![[0.3, 0.4, 0.6]], vec![[1.5, -0.5, 0.25]]),
        contacts: Some(contacts(0, &[])),
    }];
    let p = profile(
        on_grid(vec![0.01, 0.05], grid(0.0, 1.0, 0.002)),
        &header,
        &frames,
    );
    assert_eq!(p.contact_frames, 1);
    for profile in &p.widths {
        // One particle: the truncation-jump error of the trapezoid is up to 0.011·h/(2.5w)
        // ≈ 1e-3 at w = 0.01.
        assert_mass(profile, p.area, header.species[0].mass, 1.5e-3);
        for row in &profile.rows {
            assert_eq!(row.contact_stress, Some([0.0; 9]));
            if let Some(v) = row.velocity {
                // One particle: V is its velocity; no fluctuation.
                assert!((v[0] - 1.5).abs() < 1e-6 && (v[1] + 0.5).abs() < 1e-6);
                let sk = row.kinetic_stress.unwrap();
                assert!(sk.iter().all(|s| s.abs() < 1e-9 * row.density.max(1.0)));
                assert_eq!(row.total_stress.unwrap()[0], sk[0]);
            }
        }
    }
}

#[test]
fn missing_contact_channel_computes_the_rest_and_says_so() {
    let n = 50;
    let header = header(n, 0.05, 0.0, [1.0, 1.0, 1.0]);
    let mut rng = Rng::new(8);
    let frames = vec![pair(frame(
        0,
        uniform_positions(&mut rng, n, 0.2, 0.8),
        vec![[1.0, 0.0, 0.0]; n],
    ))];
    let p = profile(
        Params {
            widths: vec![0.05],
            ..Params::default()
        },
        &header,
        &frames,
    );
    assert_eq!(p.contact_frames, 0);
    assert!(
        p.notes.iter().any(|n| n.contains("skipped σ^c")),
        "{:?}",
        p.notes
    );
    assert!(p.widths[0]
        .rows
        .iter()
        .all(|r| r.contact_stress.is_none() && r.total_stress.is_none()));
    assert!(p.widths[0]
        .rows
        .iter()
        .any(|r| r.velocity == Some([1.0, 0.0, 0.0])
            || r.velocity.is_some_and(|v| (v[0] - 1.0).abs() < 1e-9)));
}

#[test]
fn per_frame_kinetic_stress_excludes_the_frame_to_frame_mean_motion() {
    // Every frame is a rigid slab moving with its own uniform velocity u_f (no thermal
    // noise): the steady σ^k sees the spread of u_f, ρ Var(u), the per-frame one sees 0.
    let n = 400;
    let header = header(n, 0.01, 0.0, [1.0, 2.0, 1.0]);
    let mut rng = Rng::new(9);
    let speeds = [0.5f32, 1.5];
    let frames: Vec<FramePair> = speeds
        .iter()
        .enumerate()
        .map(|(f, &u)| {
            pair(frame(
                f as u64,
                uniform_positions(&mut rng, n, 0.5, 1.5),
                vec![[u, 0.0, 0.0]; n],
            ))
        })
        .collect();
    let base = Params {
        direct_pass: false,
        ..on_grid(vec![0.05], grid(0.0, 2.0, 0.01))
    };
    let steady = profile(base.clone(), &header, &frames);
    let first = profile(base.clone(), &header, &frames[..1]);
    let second = profile(base.clone(), &header, &frames[1..]);
    let per_frame = profile(
        Params {
            kinetic: KineticDefinition::PerFrame,
            ..base
        },
        &header,
        &frames,
    );
    for (k, (s, f)) in steady.widths[0]
        .rows
        .iter()
        .zip(&per_frame.widths[0].rows)
        .enumerate()
    {
        if s.y > 0.8 && s.y < 1.2 {
            // Steady: ⟨M⟩ − ⟨P⟩²/⟨ρ⟩ over two frames of densities ρ_1, ρ_2 is
            // ρ_1ρ_2 (u_1 − u_2)² / (2(ρ_1 + ρ_2)).
            let (r1, r2) = (
                first.widths[0].rows[k].density,
                second.widths[0].rows[k].density,
            );
            let du = (speeds[0] - speeds[1]) as f64;
            let expected = r1 * r2 * du * du / (2.0 * (r1 + r2));
            let sk = s.kinetic_stress.unwrap()[0];
            assert!(
                (sk / expected - 1.0).abs() < 1e-9,
                "y {}: {sk} vs {expected}",
                s.y
            );
            let fk = f.kinetic_stress.unwrap()[0];
            assert!(
                fk.abs() < 1e-9 * s.density,
                "y {}: per-frame σ^k_xx {fk}",
                s.y
            );
        }
    }
}

#[test]
fn default_grid_is_half_of_each_width_and_conserves_mass() {
    let n = 2000;
    let header = header(n, 0.01, 0.0, [1.0, 3.0, 1.0]);
    let mut rng = Rng::new(10);
    let frames = resting_slab(&mut rng, n, 5);
    let p = profile(
        Params {
            widths: vec![0.01, 0.04],
            direct_pass: false,
            ..Params::default()
        },
        &header,
        &frames,
    );
    let total_mass = n as f64 * header.species[0].mass;
    for profile in &p.widths {
        assert_eq!(profile.grid.spacing, 0.5 * profile.width);
        // Grid from the wall (y = 0) to the box height.
        assert_eq!(profile.grid.y_min, 0.0);
        assert!((profile.rows.last().unwrap().y - 3.0).abs() < 1e-9);
        // h = w/2: each particle's truncation jumps cost at most 0.011·h/(2.5w) ≈ 2e-3, and
        // the errors of 10⁴ random offsets average out.
        assert_mass(profile, p.area, total_mass, 2e-3);
    }
}

#[test]
fn long_inclined_branches_match_the_closed_form_line_integral() {
    // Two rods' centres far above and below their contact point (rises 0.2 and −0.12, far
    // beyond the support of the narrow kernel): σ^c must equal Σ F⊗b ∫φ with the closed
    // form evaluated point by point (the interior of long branches is summed as steps).
    let header = header(2, 0.02, 0.3, [1.0, 1.0, 1.0]);
    let (ci, cj, c) = (
        [0.52f32, 0.75, 0.4],
        [0.45f32, 0.43, 0.58],
        [0.5f32, 0.55, 0.5],
    );
    let force = [0.7f32, 2.0, -0.4];
    let frames = vec![FramePair {
        particles: frame(0, vec![ci, cj], vec![[0.0; 3]; 2]),
        contacts: Some(contacts(0, &[(0, 1, force, c)])),
    }];
    let widths = vec![0.004, 0.03];
    let p = profile(
        Params {
            direct_pass: false,
            ..on_grid(widths.clone(), grid(0.2, 0.9, 0.001))
        },
        &header,
        &frames,
    );
    let f = force.map(|v| v as f64);
    let to64 = |v: [f32; 3]| v.map(|x| x as f64);
    let (ci, cj, c) = (to64(ci), to64(cj), to64(c));
    let bi = [ci[0] - c[0], ci[1] - c[1], ci[2] - c[2]];
    let bj = [cj[0] - c[0], cj[1] - c[1], cj[2] - c[2]];
    for profile in &p.widths {
        let kernel = Kernel::new(profile.width, 3.0, p.area);
        let scale = f[1] * bi[1] * kernel.value(0.0);
        for row in &profile.rows {
            let wi = kernel.path_integral(row.y, c[1], ci[1]);
            let wj = kernel.path_integral(row.y, c[1], cj[1]);
            let sigma = row.contact_stress.unwrap();
            for a in 0..3 {
                for b in 0..3 {
                    let expected = f[a] * bi[b] * wi - f[a] * bj[b] * wj;
                    // Step sums and table interpolation: 1e-10 of the peak value.
                    assert!(
                        (sigma[3 * a + b] - expected).abs() < 1e-10 * scale.abs(),
                        "w {} y {} component {a}{b}: {} vs {expected}",
                        profile.width,
                        row.y,
                        sigma[3 * a + b]
                    );
                }
            }
        }
    }
}

#[test]
fn direct_kinetic_stress_summed_in_the_first_pass_is_the_second_pass_to_rounding() {
    // Sheared rods of core 0.3 (segment mass: elements up to 0.15 from their centre) in two
    // layers with an empty band between, so that V is missing at some grid points and the
    // centres there are interpolated from the nearest defined V; widths on grids finer and
    // coarser than their default.
    let (n, count) = (3000, 20);
    let header = header(n, 0.02, 0.3, [1.0, 4.0, 1.0]);
    let mut rng = Rng::new(11);
    let frames: Vec<FramePair> = (0..count)
        .map(|f| {
            let positions: Vec<[f32; 3]> = (0..n)
                .map(|i| {
                    let y = if i % 2 == 0 {
                        rng.range(0.2, 1.4)
                    } else {
                        rng.range(2.6, 3.8)
                    };
                    [
                        rng.range(0.0, 1.0) as f32,
                        y as f32,
                        rng.range(0.0, 1.0) as f32,
                    ]
                })
                .collect();
            let velocities = sheared_velocities(&mut rng, &positions);
            let mut particles = frame(f, positions, velocities);
            particles.orientations = (0..n)
                .map(|_| {
                    let half = 0.5 * rng.range(-3.0, 3.0);
                    [0.0, 0.0, half.sin() as f32, half.cos() as f32]
                })
                .collect();
            pair(particles)
        })
        .collect();
    for (mass_model, grid) in [
        (MassModel::Point, GridSpec::default()),
        (MassModel::Segment { elements: 5 }, grid(0.0, 4.0, 0.013)),
    ] {
        let params = Params {
            widths: vec![0.01, 0.05, 0.2],
            grid,
            mass_model,
            ..Params::default()
        };
        let run = |second_pass: bool| {
            Profiler::new(params.clone())
                .quiet(true)
                .direct_in_second_pass(second_pass)
                .run_frames(&header, &frames)
                .expect("profile run")
        };
        let (one, two) = (run(false), run(true));
        // Three widths' sums fit: no second pass, and nothing said of one.
        assert!(
            !one.notes.iter().any(|n| n.contains("second pass")),
            "{:?}",
            one.notes
        );
        let mut missing = 0;
        for (a, b) in one.widths.iter().zip(&two.widths) {
            // The scale of Σ m v⊗v φ, from which the first pass's sums subtract the rest.
            let scale = b
                .rows
                .iter()
                .map(|r| r.density * r.velocity.map_or(0.0, |v| v.iter().map(|c| c * c).sum()))
                .fold(0.0, f64::max);
            for (ra, rb) in a.rows.iter().zip(&b.rows) {
                missing += ra.velocity.is_none() as usize;
                let (da, db) = (
                    ra.direct_kinetic_stress.unwrap(),
                    rb.direct_kinetic_stress.unwrap(),
                );
                for (x, y) in da.iter().zip(&db) {
                    // The first pass's sums are M − cross terms + squares, M = Σ m v⊗v φ:
                    // rounding of M (1e-16) times the terms summed, against its scale.
                    assert!(
                        (x - y).abs() <= 1e-12 * scale,
                        "w {} y {}: {x} vs {y}",
                        a.width,
                        ra.y
                    );
                }
            }
        }
        assert!(missing > 0, "the empty band leaves V missing somewhere");
    }
}
