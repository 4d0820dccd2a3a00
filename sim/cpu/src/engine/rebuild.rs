//! The neighbour stage as the engine drives it: the slots sorted by cell, every per-slot
//! array moved with them, the lists rebuilt and the springs carried over.

use glam::DVec3;

use crate::integrate;
use crate::neighbours::{carry_over, BuildInput};
use crate::particles::Kinds;

use super::{reset, CpuEngine};

impl CpuEngine {
    /// Sorts the slots by neighbour cell (ties by scene index, so the order depends on the
    /// positions alone), moving every per-slot array, and renumbers the current lists and
    /// their springs so that the rebuild that follows carries the springs over.
    fn reorder(&mut self) {
        let n = self.bodies.len();
        let positions: Vec<DVec3> = self
            .slot
            .iter()
            .map(|&k| self.bodies[k as usize].x)
            .collect();
        let bounding: Vec<f64> = self
            .slot
            .iter()
            .map(|&k| self.bounding[k as usize])
            .collect();
        // The cell order reads only the positions, bounding radii, base and box.
        let order = BuildInput {
            positions: &positions,
            bounding: &bounding,
            axes: &[],
            kinds: Kinds {
                props: &[],
                of: &[],
            },
            base: &self.scene.base,
            skin: self.scene.physics.skin,
            box_size: self.scene.physics.box_size,
            periodic: self.scene.physics.periodic,
        }
        .cell_order();
        if order == self.order {
            return;
        }
        // from[k]: the slot the particle of new slot k comes from; to: its inverse.
        let from: Vec<usize> = order
            .iter()
            .map(|&s| self.slot[s as usize] as usize)
            .collect();
        let mut to = vec![0u32; n];
        for (k, &f) in from.iter().enumerate() {
            to[f] = k as u32;
        }
        fn permute<T: Copy>(v: &mut Vec<T>, from: &[usize]) {
            *v = from.iter().map(|&f| v[f]).collect();
        }
        permute(&mut self.bodies, &from);
        permute(&mut self.spins, &from);
        permute(&mut self.load_forces, &from);
        if self.effects.rotation {
            permute(&mut self.load_torques, &from);
        }
        permute(&mut self.species, &from);
        permute(&mut self.bounding, &from);
        if self.effects.friction {
            permute(&mut self.wall_springs, &from);
            // Pairs stay (first < second) with ξ of the first relative to the second.
            let mut pairs: Vec<([u32; 2], DVec3)> = self
                .list
                .pairs
                .iter()
                .zip(&self.pair_springs)
                .map(|(&[i, j], &xi)| {
                    let (a, b) = (to[i as usize], to[j as usize]);
                    if a < b {
                        ([a, b], xi)
                    } else {
                        ([b, a], -xi)
                    }
                })
                .collect();
            pairs.sort_unstable_by_key(|p| p.0);
            self.list.pairs = pairs.iter().map(|p| p.0).collect();
            self.pair_springs = pairs.iter().map(|p| p.1).collect();
            let mut base: Vec<([u32; 2], DVec3)> = self
                .list
                .base_pairs
                .iter()
                .zip(&self.base_springs)
                .map(|(&[i, b], &xi)| ([to[i as usize], b], xi))
                .collect();
            base.sort_unstable_by_key(|p| p.0);
            self.list.base_pairs = base.iter().map(|p| p.0).collect();
            self.base_springs = base.iter().map(|p| p.1).collect();
        }
        for (k, &s) in order.iter().enumerate() {
            self.slot[s as usize] = k as u32;
        }
        self.order = order;
    }

    /// Rebuilds the neighbour lists, after sorting the slots when `reorder`.
    pub(super) fn rebuild(&mut self, reorder: bool) {
        if reorder {
            self.reorder();
        }
        let positions: Vec<DVec3> = self.bodies.iter().map(|b| b.x).collect();
        std::mem::swap(&mut self.pairs_scratch, &mut self.list.pairs);
        let old_pairs = std::mem::take(&mut self.pairs_scratch);
        let old_base = self.list.base_pairs.clone();
        let axes: Vec<DVec3> = self.spins.iter().map(|s| s.u).collect();
        self.list.build(&BuildInput {
            positions: &positions,
            bounding: &self.bounding,
            axes: &axes,
            kinds: Kinds {
                props: &self.species_props,
                of: &self.species,
            },
            base: &self.scene.base,
            skin: self.scene.physics.skin,
            box_size: self.scene.physics.box_size,
            periodic: self.scene.physics.periodic,
        });
        let np = self.list.pairs.len();
        if self.effects.friction {
            carry_over(
                &old_pairs,
                &self.pair_springs,
                &self.list.pairs,
                &mut self.spring_scratch,
                DVec3::ZERO,
            );
            std::mem::swap(&mut self.pair_springs, &mut self.spring_scratch);
            carry_over(
                &old_base,
                &self.base_springs,
                &self.list.base_pairs,
                &mut self.spring_scratch,
                DVec3::ZERO,
            );
            std::mem::swap(&mut self.base_springs, &mut self.spring_scratch);
        }
        self.pairs_scratch = old_pairs;
        // The pair pass clears a pair that stopped touching where its own force is not
        // zero: the own side keeps "zero force ⇒ zero torque" entry by entry through a
        // rebuild, the partner side (slots of other pairs now) starts at zero.
        self.pair_forces.resize(np, DVec3::ZERO);
        reset(&mut self.partner_forces, np, DVec3::ZERO);
        // Each pair's entries are checked once (they may hold another pair's force).
        reset(&mut self.pair_touch, np, true);
        if self.effects.rotation {
            self.pair_torques.resize(np, DVec3::ZERO);
            reset(&mut self.partner_torques, np, DVec3::ZERO);
        }
        self.tips_at_build.clear();
        let kinds = Kinds {
            props: &self.species_props,
            of: &self.species,
        };
        self.tips_at_build.extend(
            self.bodies
                .iter()
                .zip(&self.spins)
                .enumerate()
                .map(|(i, b)| integrate::tips(b, kinds.props(i))),
        );
        self.update_plan();
    }
}
