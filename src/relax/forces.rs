//! Pair forces of the overlap energy, over Verlet neighbour lists.
//!
//! A list holds, for every owned particle, the held particles (owned or
//! ghost) within the inflated contact distance plus twice the skin when it
//! was built, in (cell, id) order: the order of the neighbour cells, which
//! depends only on global coordinates, then the store order within a cell.
//! Until some particle drifts more than the skin, no pair outside the list
//! can touch. A force sums its list in order, so its bits do not depend on
//! how the box is split or how many threads run.

use super::{Geometry, Work};
use crate::particles::Particles;
use crate::plan::Plan;
use crate::rng::mix;
use rayon::prelude::*;

/// Salt of the tie-break directions (distinct from the stage salts in `rng`).
const SALT_TIE: u64 = 0x5245_4c41_5854_4945;

/// Neighbour candidates of the owned particles, compressed rows:
/// `idx[start[k]..start[k + 1]]` are those of the `k`-th owned particle.
#[derive(Debug, Default)]
pub(super) struct NeighbourList {
    start: Vec<usize>,
    idx: Vec<u32>,
}

impl NeighbourList {
    /// Candidates of the `k`-th owned particle.
    #[inline]
    fn of(&self, k: usize) -> &[u32] {
        &self.idx[self.start[k]..self.start[k + 1]]
    }

    /// Total entries.
    #[allow(dead_code)]
    pub(super) fn entries(&self) -> usize {
        self.idx.len()
    }
}

/// Builds the list from exactly binned positions.
pub(super) fn build_list(
    plan: &Plan,
    particles: &Particles,
    pos: &[[f64; 3]],
    geo: &Geometry,
) -> NeighbourList {
    let cells = plan.owned_cells();
    let grid = &plan.grid;
    // Chunks of whole cells; the concatenation is in cell order whatever
    // the chunking.
    let per_chunk = (cells.len() / (64 * rayon::current_num_threads().max(1))).max(16);
    let chunks: Vec<std::ops::Range<usize>> = (cells.start..cells.end)
        .step_by(per_chunk)
        .map(|c| c..(c + per_chunk).min(cells.end))
        .collect();
    let parts: Vec<(Vec<u32>, Vec<u32>)> = chunks
        .into_par_iter()
        .map(|range| {
            let mut counts = Vec::new();
            let mut idx = Vec::new();
            for c in range {
                let nb = plan.neighbour_cells(c);
                for i in particles.cell(c) {
                    let (pi, ri) = (pos[i], particles.r(i));
                    let before = idx.len();
                    for &nc in nb.as_slice() {
                        for j in particles.cell(nc as usize) {
                            if j == i {
                                continue;
                            }
                            let reach = (ri + particles.r(j)) * geo.inflate + 2.0 * geo.skin;
                            if grid.distance2(&pi, &pos[j]) < reach * reach {
                                idx.push(j as u32);
                            }
                        }
                    }
                    counts.push((idx.len() - before) as u32);
                }
            }
            (counts, idx)
        })
        .collect();
    let n: usize = parts.iter().map(|p| p.0.len()).sum();
    let mut list = NeighbourList {
        start: Vec::with_capacity(n + 1),
        idx: Vec::with_capacity(parts.iter().map(|p| p.1.len()).sum()),
    };
    list.start.push(0);
    for (counts, idx) in parts {
        let mut at = list.idx.len();
        for k in counts {
            at += k as usize;
            list.start.push(at);
        }
        list.idx.extend_from_slice(&idx);
    }
    list
}

/// Overlap figures of the owned particles (local; the caller reduces them).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Overlaps {
    /// Largest overlap of real spheres, relative to the smaller radius.
    pub max_overlap: f64,
    /// Overlapping pairs of real spheres, each counted by its smaller id.
    pub pairs: u64,
}

/// A unit direction for the pair (`a`, `b`), `a < b`, from their ids: the
/// push between coincident centres.
fn tie_direction(seed: u64, a: u64, b: u64) -> [f64; 3] {
    let mut h = mix(seed ^ SALT_TIE, a ^ b.rotate_left(29));
    for _ in 0..16 {
        let v = [0, 1, 2].map(|_| {
            h = crate::rng::splitmix64(h);
            (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
        });
        let n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        if n2 > 1e-4 && n2 <= 1.0 {
            let n = n2.sqrt();
            return v.map(|x| x / n);
        }
    }
    [1.0, 0.0, 0.0]
}

/// Computes the force on every owned particle into `work.force` and returns
/// the overlap figures of the real spheres.
pub(super) fn forces(
    plan: &Plan,
    particles: &Particles,
    work: &mut Work,
    geo: &Geometry,
    seed: u64,
) -> Overlaps {
    let grid = &plan.grid;
    let owned = work.owned.clone();
    let (pos, list) = (&work.pos, &work.list);
    work.force.resize(owned.len(), [0.0; 3]);
    work.force
        .par_iter_mut()
        .enumerate()
        .with_min_len(256)
        .map(|(k, f)| {
            let i = owned.start + k;
            let (pi, ri, idi) = (pos[i], particles.r(i), particles.id[i]);
            let mut acc = [0.0f64; 3];
            let mut worst = 0.0f64;
            let mut pairs = 0u64;
            for &j in list.of(k) {
                let j = j as usize;
                let rj = particles.r(j);
                let d = grid.delta(&pos[j], &pi);
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let contact = (ri + rj) * geo.inflate;
                if d2 >= contact * contact {
                    continue;
                }
                let dist = d2.sqrt();
                let real = (ri + rj - dist) / ri.min(rj);
                if real > 0.0 {
                    worst = worst.max(real);
                    pairs += (particles.id[j] > idi) as u64;
                }
                let overlap = contact - dist;
                if dist > 0.0 {
                    let s = overlap / dist;
                    acc[0] += s * d[0];
                    acc[1] += s * d[1];
                    acc[2] += s * d[2];
                } else {
                    let idj = particles.id[j];
                    let n = tie_direction(seed, idi.min(idj), idi.max(idj));
                    let s = if idi < idj { overlap } else { -overlap };
                    acc[0] += s * n[0];
                    acc[1] += s * n[1];
                    acc[2] += s * n[2];
                }
            }
            *f = acc;
            Overlaps {
                max_overlap: worst,
                pairs,
            }
        })
        .reduce(Overlaps::default, |a, b| Overlaps {
            max_overlap: a.max_overlap.max(b.max_overlap),
            pairs: a.pairs + b.pairs,
        })
}
