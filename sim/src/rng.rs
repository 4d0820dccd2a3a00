//! A small, fully specified random number generator (SplitMix64), so that a seed gives the
//! same base and the same initial packing on every platform and every dependency version.

use std::f64::consts::PI;

use glam::{DQuat, DVec3};

/// SplitMix64 (Steele, Lea, Flood 2014): a 64-bit state advanced by a Weyl increment and
/// mixed by two multiply-xorshift rounds; passes BigCrush, plenty for set-up sampling.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> SplitMix64 {
        SplitMix64 { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// Standard normal deviate (Box–Muller; one of the pair, so each call costs two
    /// uniforms).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // in (0, 1]: ln stays finite
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }

    /// Uniformly distributed rotation (Shoemake 1992: three uniforms mapped onto S³).
    pub fn rotation(&mut self) -> DQuat {
        let (u1, u2, u3) = (self.uniform(), self.uniform(), self.uniform());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (t2, t3) = (2.0 * PI * u2, 2.0 * PI * u3);
        DQuat::from_xyzw(a * t2.sin(), a * t2.cos(), b * t3.sin(), b * t3.cos()).normalize()
    }

    /// A point uniformly distributed in the axis-aligned box [lo, hi).
    pub fn point_in(&mut self, lo: DVec3, hi: DVec3) -> DVec3 {
        DVec3::new(
            self.range(lo.x, hi.x),
            self.range(lo.y, hi.y),
            self.range(lo.z, hi.z),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_mean_and_range() {
        let mut r = SplitMix64::new(7);
        let n = 100_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            sum += u;
        }
        // Standard error of the mean of U(0,1) is 1/sqrt(12 n) ≈ 9e-4: 5 sigma is 0.0046.
        assert!((sum / n as f64 - 0.5).abs() < 0.0046);
    }

    #[test]
    fn rotations_are_isotropic() {
        let mut r = SplitMix64::new(3);
        let n = 50_000;
        let mut mean_axis = DVec3::ZERO;
        let mut mean_ux2 = 0.0;
        for _ in 0..n {
            let u = r.rotation() * DVec3::X;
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
