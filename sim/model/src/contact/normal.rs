//! Normal force: the linear spring `k_n δ` (model.md §3, "Normal force"), and its f32 twin
//! `normal_force` in `normal.wgsl`.

use super::registry::{NormalForce, Parameter, SubModel};
use super::ContactLaw;

/// The linear (Hookean) normal spring F = k_n δ, reading k_n.
pub struct LinearSpring;

impl SubModel for LinearSpring {
    const NAME: &'static str = "normal spring";
    const WGSL: &'static str = include_str!("normal.wgsl");
    const PARAMETERS: &'static [Parameter] = &[Parameter {
        name: "k_n",
        value: |law| law.k_n,
    }];
}

impl NormalForce for LinearSpring {
    /// k_n δ (no clamping).
    #[inline(always)]
    fn force(law: &ContactLaw, overlap: f64) -> f64 {
        law.k_n * overlap
    }
}
