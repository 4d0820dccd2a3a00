//! The engine's plan: its buffers with their sizes, and the stages of a step with the
//! contact law they evaluate.

use chute_model::contact::registry;
use chute_model::plan::{BufferInfo, Effects};

use super::CpuEngine;

impl CpuEngine {
    pub(super) fn update_plan(&mut self) {
        fn bytes<T>(v: &Vec<T>) -> u64 {
            (v.capacity() * std::mem::size_of::<T>()) as u64
        }
        let mut buffers = vec![
            BufferInfo {
                name: "bodies (x, v, ω)".into(),
                bytes: bytes(&self.bodies),
            },
            BufferInfo {
                name: "orientations (q, rods' L, axis)".into(),
                bytes: bytes(&self.spins),
            },
            BufferInfo {
                name: "force at the end of a call".into(),
                bytes: bytes(&self.load_forces),
            },
            BufferInfo {
                name: "particle properties (r, L_c/2, m, 1/I)".into(),
                bytes: bytes(&self.species_props) + bytes(&self.species) + bytes(&self.bounding),
            },
            BufferInfo {
                name: "neighbour lists and CSR indices".into(),
                bytes: self.list.bytes() + bytes(&self.pairs_scratch),
            },
            BufferInfo {
                name: "core tips at last build".into(),
                bytes: bytes(&self.tips_at_build),
            },
            BufferInfo {
                name: "pair forces and touch flags (in pair order and by partner slot)".into(),
                bytes: bytes(&self.pair_forces)
                    + bytes(&self.partner_forces)
                    + bytes(&self.pair_touch),
            },
            BufferInfo {
                name: "base and wall force per particle (base traction)".into(),
                bytes: bytes(&self.fixed_forces),
            },
        ];
        if self.effects.rotation {
            buffers.push(BufferInfo {
                name: "torque at the end of a call".into(),
                bytes: bytes(&self.load_torques),
            });
            buffers.push(BufferInfo {
                name: "pair torques (in pair order and by partner slot)".into(),
                bytes: bytes(&self.pair_torques) + bytes(&self.partner_torques),
            });
        }
        if self.effects.friction {
            buffers.push(BufferInfo {
                name: "tangential springs (pairs, base, wall, scratch)".into(),
                bytes: bytes(&self.pair_springs)
                    + bytes(&self.base_springs)
                    + bytes(&self.wall_springs)
                    + bytes(&self.spring_scratch),
            });
        }
        self.plan.buffers = buffers;
    }
}

/// Stage names of a step for the plan, with the law of the registered sub-models.
pub(super) fn stages(e: &Effects) -> Vec<String> {
    let geometry = if e.rods {
        "segment–segment"
    } else {
        "sphere–sphere"
    };
    let law = registry::description(e);
    let rotate = if e.rods {
        ", exact free-top rotation of q about L and the rod axis"
    } else {
        ""
    };
    vec![
        format!("half kick + drift{rotate} (first step of a call)"),
        "neighbour check: core tips moved > skin/2 → rebuild (cell list, half list, springs carried)".into(),
        format!("pair forces ({geometry}, {law})"),
        format!("base-sphere forces ({law})"),
        format!("gather per particle + wall contacts, half kick, half kick + drift{rotate}"),
    ]
}
