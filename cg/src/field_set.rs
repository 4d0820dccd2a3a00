//! The field set: the coarse-grained sums kept at each grid point (model.md §5–6), one named
//! member per field with its formula. φ is the kernel weight of a mass element (or a
//! contact) at the grid point, ∂φ its y derivative.
//!
//! A new summed field is one new member of [`FieldSums`]: the macro gives it its zero and
//! its share of the `+=` that merges the sums of two threads.

/// A sum that merges with another of the same shape, component by component.
pub trait Merge {
    /// Adds `other` to `self`.
    fn merge(&mut self, other: &Self);
}

impl Merge for f64 {
    fn merge(&mut self, other: &f64) {
        *self += other;
    }
}

impl<const N: usize> Merge for [f64; N] {
    fn merge(&mut self, other: &[f64; N]) {
        for (a, b) in self.iter_mut().zip(other) {
            *a += b;
        }
    }
}

/// Declares the field set from its list of members, with the zero and the `+=` that go
/// through every member: the list is written once.
macro_rules! field_set {
    (
        $(#[$doc:meta])*
        pub struct $name:ident {
            $($(#[$member_doc:meta])* pub $member:ident: $ty:ty,)*
        }
    ) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, Default, PartialEq)]
        pub struct $name {
            $($(#[$member_doc])* pub $member: $ty,)*
        }

        impl std::ops::AddAssign<&$name> for $name {
            fn add_assign(&mut self, other: &$name) {
                $(Merge::merge(&mut self.$member, &other.$member);)*
            }
        }

        impl Merge for $name {
            fn merge(&mut self, other: &$name) {
                *self += other;
            }
        }
    };
}

field_set! {
    /// The sums of the mass elements at one grid point, over frames; the time averages
    /// divide them by the frames used. Symmetric tensors are stored xx, xy,
    /// xz, yy, yz, zz; full tensors row-major.
    pub struct FieldSums {
        /// ρ = Σ m φ.
        pub density: f64,
        /// Σ V_p φ, the solid (volume) fraction.
        pub volume_fraction: f64,
        /// P = Σ m v φ.
        pub momentum: [f64; 3],
        /// ∂_y ρ = Σ m ∂φ.
        pub density_gradient: f64,
        /// ∂_y P = Σ m v ∂φ.
        pub momentum_gradient: [f64; 3],
        /// M = Σ m v⊗v φ (symmetric).
        pub momentum_flux: [f64; 6],
        /// ρD_y = Σ m (y − y_i)² φ, y_i the particle's centre.
        pub second_moment: f64,
        /// Σ m (3u⊗u − I)/2 φ (symmetric), u the rod axis.
        pub order_density: [f64; 6],
        /// Per-frame kinetic stress M − P⊗P/ρ (symmetric), summed over particle frames.
        pub frame_kinetic_stress: [f64; 6],
    }
}

field_set! {
    /// The sums of the contacts at one grid point, over contact frames: apart from
    /// [`FieldSums`], so that a frame's contacts are summed while its particles are.
    pub struct ContactSums {
        /// σ^c = Σ F⊗b ∫_0^1 φ(y − c_y − s b_y) ds over contact branches b (full tensor,
        /// row-major).
        pub contact_stress: [f64; 9],
        /// Interaction force density of the fixed bodies, Σ F φ(y − c_y).
        pub base_force: [f64; 3],
    }
}

/// Sums of the second pass, Σ m (v − V(y_i))⊗(v − V(y_i)) φ (symmetric), per width and grid
/// point: the direct kinetic stress about the first pass's velocity V at each centre y_i.
pub type DirectSums = Vec<Vec<[f64; 6]>>;

/// Adds `other` to `target`, grid point by grid point, for every width.
pub fn add_into<T: Merge>(target: &mut [Vec<T>], other: &[Vec<T>]) {
    for (a, b) in target.iter_mut().zip(other) {
        for (x, y) in a.iter_mut().zip(b) {
            x.merge(y);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merging_adds_every_member() {
        let mut a = FieldSums {
            density: 1.0,
            momentum: [1.0, 2.0, 3.0],
            ..FieldSums::default()
        };
        let b = FieldSums {
            density: 2.0,
            second_moment: 4.0,
            momentum: [1.0; 3],
            ..FieldSums::default()
        };
        a += &b;
        assert_eq!(a.density, 3.0);
        assert_eq!(a.second_moment, 4.0);
        assert_eq!(a.momentum, [2.0, 3.0, 4.0]);
        assert_eq!(a.frame_kinetic_stress, [0.0; 6]);
        let mut c = ContactSums {
            contact_stress: [0.5; 9],
            ..ContactSums::default()
        };
        c += &ContactSums {
            contact_stress: [0.25; 9],
            base_force: [1.0; 3],
        };
        assert_eq!(c.contact_stress, [0.75; 9]);
        assert_eq!(c.base_force, [1.0; 3]);
    }
}
