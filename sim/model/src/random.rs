//! Geometric draws from the project's generator ([`chute_formats::rng::SplitMix64`]):
//! orientations and random vectors — for set-ups and tests alike.

use chute_formats::rng::SplitMix64;
use glam::{DQuat, DVec3};

/// Random geometry on top of a stream of uniform numbers.
pub trait RandomGeometry {
    /// Uniformly distributed unit quaternion (Shoemake's method).
    fn orientation(&mut self) -> DQuat;
    /// Vector with components uniform in [−a, a).
    fn vector(&mut self, a: f64) -> DVec3;
}

impl RandomGeometry for SplitMix64 {
    fn orientation(&mut self) -> DQuat {
        let (u1, u2, u3) = (self.uniform(), self.uniform(), self.uniform());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (t2, t3) = (std::f64::consts::TAU * u2, std::f64::consts::TAU * u3);
        DQuat::from_xyzw(a * t2.sin(), a * t2.cos(), b * t3.sin(), b * t3.cos()).normalize()
    }

    fn vector(&mut self, a: f64) -> DVec3 {
        DVec3::new(self.range(-a, a), self.range(-a, a), self.range(-a, a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientations_are_isotropic() {
        let mut r = SplitMix64::new(3);
        let n = 50_000;
        let mut mean_axis = DVec3::ZERO;
        let mut mean_ux2 = 0.0;
        for _ in 0..n {
            let u = r.orientation() * DVec3::X;
            mean_axis += u;
            mean_ux2 += u.x * u.x;
        }
        mean_axis /= n as f64;
        mean_ux2 /= n as f64;
        // Isotropic unit vectors: <u> = 0 (std 1/sqrt(3n) ≈ 2.6e-3 per component) and
        // <u_x²> = 1/3 (std sqrt(4/45/n) ≈ 1.3e-3); bounds are about 5 sigma.
        assert!(mean_axis.length() < 0.015, "{mean_axis}");
        assert!((mean_ux2 - 1.0 / 3.0).abs() < 0.007, "{mean_ux2}");
    }
}
