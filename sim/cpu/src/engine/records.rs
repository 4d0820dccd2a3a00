//! The engine's contacts and springs in scene indices: the contact records of a recording
//! evaluation, and the springs a state carries in and out, in the order an unpermuted
//! engine's lists would give them.

use glam::DVec3;

use chute_formats::Partner;
use chute_model::engine::ContactRecord;
use chute_model::state::Spring;

use super::CpuEngine;

impl CpuEngine {
    pub(super) fn import_springs(&mut self, springs: &[Spring]) {
        for s in springs {
            if s.i as usize >= self.bodies.len() {
                continue;
            }
            let i = self.slot[s.i as usize];
            match Partner::decode(s.j) {
                Partner::Particle(j) if (j as usize) < self.bodies.len() && j != s.i => {
                    let j = self.slot[j as usize];
                    let (a, b, xi) = if i < j { (i, j, s.xi) } else { (j, i, -s.xi) };
                    if let Some(k) = self.list.find_pair(a, b) {
                        self.pair_springs[k] = xi;
                    }
                }
                Partner::Base(b) => {
                    if let Some(k) = self.list.find_base_pair(i, b) {
                        self.base_springs[k] = s.xi;
                    }
                }
                Partner::Wall(e) => self.wall_springs[i as usize][e.min(1) as usize] = s.xi,
                Partner::Particle(_) => {}
            }
        }
    }

    /// Contact records of the evaluation just done, from the geometry its force pass kept,
    /// in scene indices, sorted as the lists of an unpermuted engine would give them:
    /// particle pairs by (i, j), i < j, then base contacts by (i, b), then wall contacts
    /// by particle.
    pub(super) fn collect_records(&mut self) {
        self.records.clear();
        let order = &self.order;
        let bodies = &self.bodies;
        let touching = self
            .list
            .pairs
            .iter()
            .zip(&self.pair_geometry)
            .zip(&self.pair_forces);
        for ((&[i, j], g), &force) in touching {
            let Some(g) = g else { continue };
            let (si, sj) = (order[i as usize], order[j as usize]);
            // The point lies next to the record's first particle, even across a seam.
            self.records.push(if si < sj {
                ContactRecord {
                    i: si,
                    j: sj,
                    force,
                    point: bodies[i as usize].x + g.lever_i,
                }
            } else {
                ContactRecord {
                    i: sj,
                    j: si,
                    force: -force,
                    point: bodies[j as usize].x + g.lever_j,
                }
            });
        }
        self.records.sort_unstable_by_key(|r| (r.i, r.j));
        let base_from = self.records.len();
        for (&[i, b], touch) in self.list.base_pairs.iter().zip(&self.base_record) {
            let Some(t) = touch else { continue };
            self.records.push(ContactRecord {
                i: order[i as usize],
                j: Partner::Base(b).encode(),
                force: t.force,
                point: bodies[i as usize].x + t.lever,
            });
        }
        // Base codes are the base index with a flag bit: sorting the codes sorts by index.
        self.records[base_from..].sort_unstable_by_key(|r| (r.i, r.j));
        for &i in &self.slot {
            let i = i as usize;
            for (e, touch) in self.wall_record[i].iter().enumerate() {
                let Some(t) = touch else { continue };
                self.records.push(ContactRecord {
                    i: order[i],
                    j: Partner::Wall(e as u8).encode(),
                    force: t.force,
                    point: bodies[i].x + t.lever,
                });
            }
        }
        self.pair_geometry = Vec::new();
        self.base_record = Vec::new();
        self.wall_record = Vec::new();
    }

    /// The springs of the current state, in scene indices and in the order of an unpermuted
    /// engine's lists: pairs by (i, j), i < j, with ξ of i relative to j; base pairs by
    /// (i, b); wall by i. Empty without friction.
    pub(super) fn springs(&self) -> Vec<Spring> {
        let order = &self.order;
        let mut springs = Vec::new();
        if self.effects.friction {
            for (k, &[i, j]) in self.list.pairs.iter().enumerate() {
                let xi = self.pair_springs[k];
                if xi != DVec3::ZERO {
                    let (si, sj) = (order[i as usize], order[j as usize]);
                    springs.push(if si < sj {
                        Spring { i: si, j: sj, xi }
                    } else {
                        Spring {
                            i: sj,
                            j: si,
                            xi: -xi,
                        }
                    });
                }
            }
            springs.sort_unstable_by_key(|s| (s.i, s.j));
            let base_from = springs.len();
            for (k, &[i, b]) in self.list.base_pairs.iter().enumerate() {
                if self.base_springs[k] != DVec3::ZERO {
                    springs.push(Spring {
                        i: order[i as usize],
                        j: Partner::Base(b).encode(),
                        xi: self.base_springs[k],
                    });
                }
            }
            // Base codes are the base index with a flag bit: sorting the codes sorts by index.
            springs[base_from..].sort_unstable_by_key(|s| (s.i, s.j));
            for (i, &k) in self.slot.iter().enumerate() {
                for (e, &xi) in self.wall_springs[k as usize].iter().enumerate() {
                    if xi != DVec3::ZERO {
                        springs.push(Spring {
                            i: i as u32,
                            j: Partner::Wall(e as u8).encode(),
                            xi,
                        });
                    }
                }
            }
        }
        springs
    }
}
