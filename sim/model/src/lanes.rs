//! Lane arithmetic: the screening part of the contact geometry written once, for one
//! `f64` and for four pairs at a time ([`F64x4`]), so that the CPU engine's pair pass can
//! test four pairs in the registers of one AVX2 vector without a second copy of the
//! geometry.
//!
//! Every operation of [`F64x4`] applies the `f64` operation of the same name to each lane,
//! and branches are written as [`Real::select`] of both values, so a lane rounds exactly
//! as the scalar code does: the four-lane pass gives the same bits as one pair at a time.

use std::ops::{Add, BitAnd, Div, Mul, Neg, Not, Sub};

use glam::{DQuat, DVec3};

/// A real number type the geometry is written over: `f64`, or [`F64x4`] (four lanes).
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// The outcome of a comparison, per lane.
    type Mask: LaneMask;
    /// Number of lanes.
    const LANES: usize;
    /// Lane `l`.
    fn lane(self, l: usize) -> f64;
    /// Sets lane `l` to `x`.
    fn set_lane(&mut self, l: usize, x: f64);
    /// The value `x` in every lane.
    fn splat(x: f64) -> Self;
    /// self > other (false where either is NaN).
    fn gt(self, other: Self) -> Self::Mask;
    /// self < other (false where either is NaN).
    fn lt(self, other: Self) -> Self::Mask;
    /// self ≥ other (false where either is NaN).
    fn ge(self, other: Self) -> Self::Mask;
    /// self ≤ other (false where either is NaN).
    fn le(self, other: Self) -> Self::Mask;
    /// `if_true` where `mask` holds, else `if_false`.
    fn select(mask: Self::Mask, if_true: Self, if_false: Self) -> Self;
    /// [`f64::max`] per lane.
    fn max(self, other: Self) -> Self;
    /// [`f64::min`] per lane.
    fn min(self, other: Self) -> Self;
    /// [`f64::abs`] per lane.
    fn abs(self) -> Self;
    /// Calls `f(l)` for each lane `l` where `mask` does not hold: how a lane-wise formula
    /// hands its rare cases (an angle past a series' range, say) to the scalar code.
    #[inline(always)]
    fn for_lanes_without(mask: Self::Mask, mut f: impl FnMut(usize)) {
        for l in 0..Self::LANES {
            if !mask.lane(l) {
                f(l);
            }
        }
    }
    /// [`f64::clamp`] to `[lo, hi]` (with lo ≤ hi): as `f64::clamp`, lo where below it,
    /// then hi where above it, so a NaN stays NaN.
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        let x = Self::select(self.lt(lo), lo, self);
        Self::select(x.gt(hi), hi, x)
    }
}

/// A comparison's outcome per lane (`bool` for one lane).
pub trait LaneMask: Copy + BitAnd<Output = Self> + Not<Output = Self> {
    /// Lane `l`.
    fn lane(self, l: usize) -> bool;
    /// Whether any lane holds (a formula skips what no lane needs).
    fn any(self) -> bool;
}

impl LaneMask for bool {
    #[inline(always)]
    fn lane(self, _l: usize) -> bool {
        self
    }
    #[inline(always)]
    fn any(self) -> bool {
        self
    }
}

impl Real for f64 {
    type Mask = bool;
    const LANES: usize = 1;
    #[inline(always)]
    fn lane(self, _l: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn set_lane(&mut self, _l: usize, x: f64) {
        *self = x;
    }
    #[inline(always)]
    fn splat(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn gt(self, other: f64) -> bool {
        self > other
    }
    #[inline(always)]
    fn lt(self, other: f64) -> bool {
        self < other
    }
    #[inline(always)]
    fn ge(self, other: f64) -> bool {
        self >= other
    }
    #[inline(always)]
    fn le(self, other: f64) -> bool {
        self <= other
    }
    #[inline(always)]
    fn select(mask: bool, if_true: f64, if_false: f64) -> f64 {
        if mask {
            if_true
        } else {
            if_false
        }
    }
    #[inline(always)]
    fn max(self, other: f64) -> f64 {
        f64::max(self, other)
    }
    #[inline(always)]
    fn min(self, other: f64) -> f64 {
        f64::min(self, other)
    }
    #[inline(always)]
    fn abs(self) -> f64 {
        f64::abs(self)
    }
}

/// Number of lanes of [`F64x4`].
pub const LANES: usize = 4;

/// Two `f64` lanes, the unit [`F64x4`] is built of: an SSE2 register on x86_64 (SSE2 is
/// part of every x86_64 CPU, so its operations inline anywhere, and inside the engine's
/// AVX2 kernels they are coded as VEX instructions), an array elsewhere.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod pair {
    use std::arch::x86_64::*;

    /// Two lanes.
    pub type Pair = __m128d;

    /// The lanes (a, b).
    #[inline(always)]
    pub fn new(a: f64, b: f64) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_set_pd(b, a) }
    }
    /// Lane 0 and lane 1.
    #[inline(always)]
    pub fn lanes(x: Pair) -> [f64; 2] {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { [_mm_cvtsd_f64(x), _mm_cvtsd_f64(_mm_unpackhi_pd(x, x))] }
    }
    /// One SSE2 instruction per lane-wise operation of two [`Pair`]s.
    macro_rules! lane_wise {
        ($($(#[$doc:meta])* $name:ident => $intrinsic:ident;)*) => {$(
            $(#[$doc])*
            #[inline(always)]
            pub fn $name(a: Pair, b: Pair) -> Pair {
                // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
                unsafe { $intrinsic(a, b) }
            }
        )*};
    }

    lane_wise! {
        add => _mm_add_pd;
        sub => _mm_sub_pd;
        mul => _mm_mul_pd;
        div => _mm_div_pd;
        /// Per lane: all ones where the comparison holds (false with a NaN: ordered).
        gt => _mm_cmpgt_pd;
        lt => _mm_cmplt_pd;
        ge => _mm_cmpge_pd;
        le => _mm_cmple_pd;
        /// Mask operations (a mask is a [`Pair`] of all-ones or all-zeros lanes).
        and => _mm_and_pd;
        or => _mm_or_pd;
    }

    /// −a: the sign bit flipped, as `f64`'s negation.
    #[inline(always)]
    pub fn neg(a: Pair) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_xor_pd(a, _mm_set1_pd(-0.0)) }
    }
    /// |a|: the sign bit cleared, as [`f64::abs`].
    #[inline(always)]
    pub fn abs(a: Pair) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_andnot_pd(_mm_set1_pd(-0.0), a) }
    }
    /// Where `mask`, `a`, else `b`.
    #[inline(always)]
    pub fn select(mask: Pair, a: Pair, b: Pair) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_or_pd(_mm_and_pd(mask, a), _mm_andnot_pd(mask, b)) }
    }
    /// [`f64::max`] per lane, as LLVM lowers it on x86: `b` where `a` is NaN, else
    /// `maxpd(b, a)` (`b` if `b > a`, else `a`).
    #[inline(always)]
    pub fn max(a: Pair, b: Pair) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { select(_mm_cmpunord_pd(a, a), b, _mm_max_pd(b, a)) }
    }
    /// [`f64::min`] per lane, likewise.
    #[inline(always)]
    pub fn min(a: Pair, b: Pair) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { select(_mm_cmpunord_pd(a, a), b, _mm_min_pd(b, a)) }
    }
    #[inline(always)]
    pub fn not(a: Pair) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_xor_pd(a, _mm_castsi128_pd(_mm_set1_epi64x(-1))) }
    }
    /// Whether either lane of the mask holds.
    #[inline(always)]
    pub fn mask_any(mask: Pair) -> bool {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_movemask_pd(mask) != 0 }
    }
    /// The mask's two lanes.
    #[inline(always)]
    pub fn mask_lanes(mask: Pair) -> [bool; 2] {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe {
            let bits = _mm_movemask_pd(mask);
            [bits & 1 != 0, bits & 2 != 0]
        }
    }
    /// A mask of `m` in both lanes.
    #[inline(always)]
    pub fn mask_splat(m: bool) -> Pair {
        // SAFETY: SSE2 is enabled on every x86_64 target (checked by the cfg above).
        unsafe { _mm_castsi128_pd(_mm_set1_epi64x(-(m as i64))) }
    }
}

/// [`pair`] as arrays, where there is no SSE2.
#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
mod pair {
    /// Two lanes (a mask: two lanes of `f64::from_bits(0 or !0)`).
    pub type Pair = [f64; 2];

    fn map2(a: Pair, b: Pair, f: impl Fn(f64, f64) -> f64) -> Pair {
        [f(a[0], b[0]), f(a[1], b[1])]
    }
    fn mask_of(m: bool) -> f64 {
        f64::from_bits(if m { !0 } else { 0 })
    }
    fn holds(m: f64) -> bool {
        m.to_bits() != 0
    }
    pub fn new(a: f64, b: f64) -> Pair {
        [a, b]
    }
    pub fn lanes(x: Pair) -> [f64; 2] {
        x
    }
    pub fn add(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| x + y)
    }
    pub fn sub(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| x - y)
    }
    pub fn mul(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| x * y)
    }
    pub fn div(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| x / y)
    }
    pub fn neg(a: Pair) -> Pair {
        [-a[0], -a[1]]
    }
    pub fn abs(a: Pair) -> Pair {
        [a[0].abs(), a[1].abs()]
    }
    pub fn gt(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| mask_of(x > y))
    }
    pub fn lt(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| mask_of(x < y))
    }
    pub fn ge(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| mask_of(x >= y))
    }
    pub fn le(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| mask_of(x <= y))
    }
    pub fn select(mask: Pair, a: Pair, b: Pair) -> Pair {
        [0, 1].map(|l| if holds(mask[l]) { a[l] } else { b[l] })
    }
    pub fn max(a: Pair, b: Pair) -> Pair {
        map2(a, b, f64::max)
    }
    pub fn min(a: Pair, b: Pair) -> Pair {
        map2(a, b, f64::min)
    }
    pub fn and(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| mask_of(holds(x) && holds(y)))
    }
    pub fn not(a: Pair) -> Pair {
        a.map(|x| mask_of(!holds(x)))
    }
    pub fn or(a: Pair, b: Pair) -> Pair {
        map2(a, b, |x, y| mask_of(holds(x) || holds(y)))
    }
    pub fn mask_any(mask: Pair) -> bool {
        holds(mask[0]) || holds(mask[1])
    }
    pub fn mask_lanes(mask: Pair) -> [bool; 2] {
        mask.map(holds)
    }
    pub fn mask_splat(m: bool) -> Pair {
        [mask_of(m); 2]
    }
}

use pair::Pair;

/// Four `f64` lanes, each operated on as an `f64` (module docs): two [`pair`]s.
#[derive(Clone, Copy)]
pub struct F64x4([Pair; 2]);

/// The outcome of a comparison of two [`F64x4`], lane by lane.
#[derive(Clone, Copy)]
pub struct Mask4([Pair; 2]);

impl F64x4 {
    /// The lanes `f(0), …, f(3)`.
    #[inline(always)]
    pub fn from_fn(mut f: impl FnMut(usize) -> f64) -> F64x4 {
        let v: [f64; LANES] = std::array::from_fn(&mut f);
        F64x4([pair::new(v[0], v[1]), pair::new(v[2], v[3])])
    }

    /// The four lanes.
    #[inline(always)]
    pub fn to_array(self) -> [f64; LANES] {
        let ([a, b], [c, d]) = (pair::lanes(self.0[0]), pair::lanes(self.0[1]));
        [a, b, c, d]
    }

    /// `f` applied to both pairs.
    #[inline(always)]
    fn map(self, f: impl Fn(Pair) -> Pair) -> F64x4 {
        F64x4([f(self.0[0]), f(self.0[1])])
    }

    /// `f` applied to both pairs of self and other.
    #[inline(always)]
    fn zip(self, other: F64x4, f: impl Fn(Pair, Pair) -> Pair) -> F64x4 {
        F64x4([f(self.0[0], other.0[0]), f(self.0[1], other.0[1])])
    }

    /// The comparison `f` of both pairs.
    #[inline(always)]
    fn compare(self, other: F64x4, f: impl Fn(Pair, Pair) -> Pair) -> Mask4 {
        Mask4(self.zip(other, f).0)
    }
}

impl std::fmt::Debug for F64x4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.to_array().fmt(f)
    }
}

impl Mask4 {
    /// `m` in every lane.
    #[inline(always)]
    pub fn splat(m: bool) -> Mask4 {
        Mask4([pair::mask_splat(m); 2])
    }
}

impl Mask4 {
    /// The four lanes.
    #[inline(always)]
    pub fn to_array(self) -> [bool; LANES] {
        let ([a, b], [c, d]) = (pair::mask_lanes(self.0[0]), pair::mask_lanes(self.0[1]));
        [a, b, c, d]
    }
}

impl LaneMask for Mask4 {
    #[inline(always)]
    fn lane(self, l: usize) -> bool {
        pair::mask_lanes(self.0[l / 2])[l % 2]
    }
    #[inline(always)]
    fn any(self) -> bool {
        pair::mask_any(pair::or(self.0[0], self.0[1]))
    }
}

macro_rules! lane_wise {
    ($trait:ident, $method:ident) => {
        impl $trait for F64x4 {
            type Output = F64x4;
            #[inline(always)]
            fn $method(self, other: F64x4) -> F64x4 {
                self.zip(other, pair::$method)
            }
        }
    };
}
lane_wise!(Add, add);
lane_wise!(Sub, sub);
lane_wise!(Mul, mul);
lane_wise!(Div, div);

impl Neg for F64x4 {
    type Output = F64x4;
    #[inline(always)]
    fn neg(self) -> F64x4 {
        self.map(pair::neg)
    }
}

impl BitAnd for Mask4 {
    type Output = Mask4;
    #[inline(always)]
    fn bitand(self, other: Mask4) -> Mask4 {
        Mask4([
            pair::and(self.0[0], other.0[0]),
            pair::and(self.0[1], other.0[1]),
        ])
    }
}

impl Not for Mask4 {
    type Output = Mask4;
    #[inline(always)]
    fn not(self) -> Mask4 {
        Mask4([pair::not(self.0[0]), pair::not(self.0[1])])
    }
}

impl Real for F64x4 {
    type Mask = Mask4;
    const LANES: usize = LANES;
    #[inline(always)]
    fn lane(self, l: usize) -> f64 {
        pair::lanes(self.0[l / 2])[l % 2]
    }
    #[inline(always)]
    fn set_lane(&mut self, l: usize, x: f64) {
        let mut v = self.to_array();
        v[l] = x;
        *self = F64x4::from_fn(|k| v[k]);
    }
    #[inline(always)]
    fn splat(x: f64) -> F64x4 {
        F64x4([pair::new(x, x); 2])
    }
    #[inline(always)]
    fn gt(self, other: F64x4) -> Mask4 {
        self.compare(other, pair::gt)
    }
    #[inline(always)]
    fn lt(self, other: F64x4) -> Mask4 {
        self.compare(other, pair::lt)
    }
    #[inline(always)]
    fn ge(self, other: F64x4) -> Mask4 {
        self.compare(other, pair::ge)
    }
    #[inline(always)]
    fn le(self, other: F64x4) -> Mask4 {
        self.compare(other, pair::le)
    }
    #[inline(always)]
    fn select(mask: Mask4, if_true: F64x4, if_false: F64x4) -> F64x4 {
        F64x4([
            pair::select(mask.0[0], if_true.0[0], if_false.0[0]),
            pair::select(mask.0[1], if_true.0[1], if_false.0[1]),
        ])
    }
    #[inline(always)]
    fn max(self, other: F64x4) -> F64x4 {
        self.zip(other, pair::max)
    }
    #[inline(always)]
    fn min(self, other: F64x4) -> F64x4 {
        self.zip(other, pair::min)
    }
    #[inline(always)]
    fn abs(self) -> F64x4 {
        self.map(pair::abs)
    }
}

/// A 3-vector over [`Real`] lanes, with the operations of `glam::DVec3` the geometry uses,
/// each in the order of its `DVec3` counterpart (so `V3<f64>` rounds as `DVec3`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V3<R> {
    /// x component.
    pub x: R,
    /// y component.
    pub y: R,
    /// z component.
    pub z: R,
}

impl<R: Real> V3<R> {
    /// (x·x') + (y·y') + (z·z'), summed left to right as `DVec3::dot`.
    #[inline(always)]
    pub fn dot(self, other: V3<R>) -> R {
        self.x * other.x + self.y * other.y + self.z * other.z
    }

    /// The dot product with itself.
    #[inline(always)]
    pub fn length_squared(self) -> R {
        self.dot(self)
    }

    /// s · self, component by component.
    #[inline(always)]
    pub fn scaled(self, s: R) -> V3<R> {
        V3 {
            x: s * self.x,
            y: s * self.y,
            z: s * self.z,
        }
    }
}

impl<R: Real> Add for V3<R> {
    type Output = V3<R>;
    #[inline(always)]
    fn add(self, o: V3<R>) -> V3<R> {
        V3 {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
}

impl<R: Real> Sub for V3<R> {
    type Output = V3<R>;
    #[inline(always)]
    fn sub(self, o: V3<R>) -> V3<R> {
        V3 {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
}

impl From<DVec3> for V3<f64> {
    #[inline(always)]
    fn from(v: DVec3) -> V3<f64> {
        V3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<V3<f64>> for DVec3 {
    #[inline(always)]
    fn from(v: V3<f64>) -> DVec3 {
        DVec3::new(v.x, v.y, v.z)
    }
}

impl V3<F64x4> {
    /// The four vectors `f(0), …, f(3)` as lanes.
    #[inline(always)]
    pub fn from_fn(mut f: impl FnMut(usize) -> DVec3) -> V3<F64x4> {
        let v: [DVec3; LANES] = std::array::from_fn(&mut f);
        V3 {
            x: F64x4::from_fn(|l| v[l].x),
            y: F64x4::from_fn(|l| v[l].y),
            z: F64x4::from_fn(|l| v[l].z),
        }
    }
}

impl V3<F64x4> {
    /// The four vectors, lane by lane.
    #[inline(always)]
    pub fn to_array(self) -> [DVec3; LANES] {
        let (x, y, z) = (self.x.to_array(), self.y.to_array(), self.z.to_array());
        std::array::from_fn(|l| DVec3::new(x[l], y[l], z[l]))
    }
}

impl<R: Real> V3<R> {
    /// Lane `l` as a `DVec3`.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> DVec3 {
        DVec3::new(self.x.lane(l), self.y.lane(l), self.z.lane(l))
    }

    /// Sets lane `l` to `v`.
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, v: DVec3) {
        self.x.set_lane(l, v.x);
        self.y.set_lane(l, v.y);
        self.z.set_lane(l, v.z);
    }
}

/// A quaternion over [`Real`] lanes, with the operations of `glam::DQuat` the rotation of
/// a drift uses, each in the order of its `DQuat` counterpart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quat<R> {
    /// x (i) component.
    pub x: R,
    /// y (j) component.
    pub y: R,
    /// z (k) component.
    pub z: R,
    /// w (real) component.
    pub w: R,
}

impl<R: Real> Quat<R> {
    /// x² + y² + z² + w², summed left to right as `DQuat::length_squared`.
    #[inline(always)]
    pub fn length_squared(self) -> R {
        self.x * self.x + self.y * self.y + self.z * self.z + self.w * self.w
    }

    /// Every component times `s`.
    #[inline(always)]
    pub fn scaled(self, s: R) -> Quat<R> {
        Quat {
            x: self.x * s,
            y: self.y * s,
            z: self.z * s,
            w: self.w * s,
        }
    }

    /// Lane `l` as a `DQuat`.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> DQuat {
        DQuat::from_xyzw(
            self.x.lane(l),
            self.y.lane(l),
            self.z.lane(l),
            self.w.lane(l),
        )
    }

    /// Sets lane `l` to `q`.
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, q: DQuat) {
        self.x.set_lane(l, q.x);
        self.y.set_lane(l, q.y);
        self.z.set_lane(l, q.z);
        self.w.set_lane(l, q.w);
    }
}

impl<R: Real> Mul for Quat<R> {
    type Output = Quat<R>;
    /// The Hamilton product self · rhs, term by term as `DQuat::mul_quat`.
    #[inline(always)]
    fn mul(self, rhs: Quat<R>) -> Quat<R> {
        let Quat {
            x: x0,
            y: y0,
            z: z0,
            w: w0,
        } = self;
        let Quat {
            x: x1,
            y: y1,
            z: z1,
            w: w1,
        } = rhs;
        Quat {
            x: w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            y: w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
            z: w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1,
            w: w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
        }
    }
}

impl From<DQuat> for Quat<f64> {
    #[inline(always)]
    fn from(q: DQuat) -> Quat<f64> {
        Quat {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }
    }
}

impl Quat<F64x4> {
    /// The four quaternions, lane by lane.
    #[inline(always)]
    pub fn to_array(self) -> [DQuat; LANES] {
        let (x, y) = (self.x.to_array(), self.y.to_array());
        let (z, w) = (self.z.to_array(), self.w.to_array());
        std::array::from_fn(|l| DQuat::from_xyzw(x[l], y[l], z[l], w[l]))
    }

    /// The four quaternions `f(0), …, f(3)` as lanes.
    #[inline(always)]
    pub fn from_fn(mut f: impl FnMut(usize) -> DQuat) -> Quat<F64x4> {
        let q: [DQuat; LANES] = std::array::from_fn(&mut f);
        Quat {
            x: F64x4::from_fn(|l| q[l].x),
            y: F64x4::from_fn(|l| q[l].y),
            z: F64x4::from_fn(|l| q[l].z),
            w: F64x4::from_fn(|l| q[l].w),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equal bits, or both NaN.
    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// Each lane of every operation is bitwise the f64 operation, NaN, infinities and
    /// signed zeros included: that is what lets the four-lane passes give the bits of the
    /// scalar ones. (`f64::max` and `min` may return either zero of +0 and −0: that case
    /// only asks for a zero of either sign.)
    #[test]
    fn lanes_round_as_scalars() {
        let values = [
            0.0,
            -0.0,
            1.0,
            -2.5,
            1e-300,
            3.0e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            0.1,
        ];
        for n in 0..values.len() {
            let a = F64x4::from_fn(|l| values[(n + l) % values.len()]);
            for &b0 in &values {
                let b = F64x4::from_fn(|l| values[(n + 3 * l + 1) % values.len()] * b0);
                check_lanes(a, b);
            }
        }
    }

    /// The checks of [`lanes_round_as_scalars`] for one pair of lane vectors.
    fn check_lanes(a: F64x4, b: F64x4) {
        type Op = fn(f64, f64) -> f64;
        let cases: [(F64x4, Op); 4] = [
            (a + b, |x, y| x + y),
            (a - b, |x, y| x - y),
            (a * b, |x, y| x * y),
            (a / b, |x, y| x / y),
        ];
        let (lo, hi) = (F64x4::splat(-1.0), F64x4::splat(2.0));
        let zeros = |x: f64, y: f64| x == 0.0 && y == 0.0;
        for l in 0..LANES {
            let (x, y) = (a.lane(l), b.lane(l));
            for (lanes, scalar) in cases {
                assert!(same(lanes.lane(l), scalar(x, y)), "{x} {y} lane {l}");
            }
            let (max, min) = (Real::max(a, b).lane(l), Real::min(a, b).lane(l));
            if zeros(x, y) {
                assert!(max == 0.0 && min == 0.0, "{x} {y}");
            } else {
                assert!(same(max, x.max(y)) && same(min, x.min(y)), "{x} {y}");
            }
            assert!(same((-a).lane(l), -x) && same(a.abs().lane(l), x.abs()));
            assert_eq!(a.gt(b).lane(l), x > y);
            assert_eq!(a.lt(b).lane(l), x < y);
            assert_eq!(a.ge(b).lane(l), x >= y);
            assert_eq!(a.le(b).lane(l), x <= y);
            assert_eq!((!a.ge(b)).lane(l), x < y || x.is_nan() || y.is_nan());
            assert_eq!((a.gt(b) & a.le(hi)).lane(l), x > y && x <= 2.0);
            assert!(same(
                F64x4::select(a.lt(b), a, b).lane(l),
                if x < y { x } else { y }
            ));
            assert!(same(a.clamp(lo, hi).lane(l), x.clamp(-1.0, 2.0)));
            assert!(same(Real::clamp(x, -1.0, 2.0), x.clamp(-1.0, 2.0)));
            let mut c = a;
            c.set_lane(l, y);
            for k in 0..LANES {
                assert!(same(c.lane(k), if k == l { y } else { a.lane(k) }));
            }
        }
    }
}
