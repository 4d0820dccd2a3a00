//! Synthetic series for the tests of this crate and of the programs that use it.

use chute_formats::rng::SplitMix64;

/// `n` samples of AR(1) noise x_k = φ x_{k−1} + √(1 − φ²) ε_k from `seed`: unit variance,
/// integrated autocorrelation time (1 + φ)/(2(1 − φ)) samples.
pub fn ar1(n: usize, phi: f64, seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64::new(seed);
    let mut x = 0.0;
    (0..n)
        .map(|_| {
            x = phi * x + (1.0 - phi * phi).sqrt() * rng.normal();
            x
        })
        .collect()
}

/// The drive of the synthetic flows of the tests: a flowing mass `mass` on a 25° chute
/// under unit gravity, energies in units of 1 and times in units of 1.
pub fn chute_drive(mass: f64) -> crate::Drive {
    let theta = 25f64.to_radians();
    crate::Drive {
        mass,
        gravity: glam::DVec3::new(theta.sin(), -theta.cos(), 0.0),
        energy_scale: 1.0,
        time_unit: 1.0,
    }
}
