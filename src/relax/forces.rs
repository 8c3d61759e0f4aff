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
use crate::particles::{Particles, Radii};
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

    /// The raw rows (benchmarks).
    #[cfg(test)]
    pub(super) fn raw(&self) -> (&[usize], &[u32]) {
        (&self.start, &self.idx)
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
    /// Largest `|F|^2 / m` (the scale of the fixed-point force norm).
    pub max_force2: f64,
    /// Largest `m |v|^2`.
    pub max_vel2: f64,
}

impl Overlaps {
    fn merge(self, b: Overlaps) -> Overlaps {
        Overlaps {
            max_overlap: self.max_overlap.max(b.max_overlap),
            pairs: self.pairs + b.pairs,
            max_force2: self.max_force2.max(b.max_force2),
            max_vel2: self.max_vel2.max(b.max_vel2),
        }
    }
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

/// Computes the force on every owned particle into `work.force`, with the
/// FIRE terms `(F . v, |F|^2 / m, m |v|^2)` into `work.terms`, and returns
/// the overlap figures of the real spheres and the terms' maxima.
pub(super) fn forces(
    plan: &Plan,
    particles: &Particles,
    work: &mut Work,
    geo: &Geometry,
    seed: u64,
) -> Overlaps {
    match &particles.radius {
        Radii::Uniform(r) => {
            let r = *r;
            forces_with::<true>(plan, particles, work, geo, seed, move |_| r)
        }
        Radii::PerParticle(v) => forces_with::<false>(plan, particles, work, geo, seed, |i| v[i]),
    }
}

/// [`forces`] with the radius of held particle `i` given by `radius(i)`;
/// `MONO` when that is one constant (the largest real overlap is then the
/// smallest distance's, so the loop needs no division for it).
fn forces_with<const MONO: bool>(
    plan: &Plan,
    particles: &Particles,
    work: &mut Work,
    geo: &Geometry,
    seed: u64,
    radius: impl Fn(usize) -> f64 + Sync,
) -> Overlaps {
    let grid = &plan.grid;
    let owned = work.owned.clone();
    let n = owned.len();
    work.force.resize(n, [0.0; 3]);
    work.terms.resize(n, [0.0; 3]);
    let (pos, list, vel, inv_mass) = (&work.pos, &work.list, &work.vel, &work.inv_mass);
    let ids = &particles.id;
    let inflate = geo.inflate;
    work.force
        .par_iter_mut()
        .zip(work.terms.par_iter_mut())
        .enumerate()
        .with_min_len(512)
        .map(|(k, (f, t))| {
            let i = owned.start + k;
            let (pi, ri, idi) = (pos[i], radius(i), ids[i]);
            // Branch-free over the candidates: while overlaps are large about
            // half of them touch, a coin flip for a branch predictor. A
            // coincident pair (d = 0) spoils this sum and takes the slow path.
            let mut acc = [0.0f64; 3];
            let mut worst = 0.0f64;
            let mut nearest = f64::INFINITY;
            let mut pairs = 0u64;
            let mut coincident = false;
            for &j in list.of(k) {
                let j = j as usize;
                let rj = radius(j);
                let d = grid.delta(&pos[j], &pi);
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let sum = ri + rj;
                let contact = sum * inflate;
                let dist = d2.sqrt();
                let s = if d2 < contact * contact {
                    contact / dist - 1.0
                } else {
                    0.0
                };
                acc[0] += s * d[0];
                acc[1] += s * d[1];
                acc[2] += s * d[2];
                coincident |= d2 == 0.0;
                if MONO {
                    nearest = nearest.min(dist);
                } else {
                    worst = worst.max((sum - dist) / ri.min(rj));
                }
                pairs += (dist < sum) as u64 & (ids[j] > idi) as u64;
            }
            if MONO && nearest < 2.0 * ri {
                worst = (2.0 * ri - nearest) / ri;
            }
            if coincident {
                acc = [0.0; 3];
                for &j in list.of(k) {
                    let j = j as usize;
                    let contact = (ri + radius(j)) * inflate;
                    let d = grid.delta(&pos[j], &pi);
                    let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    if d2 >= contact * contact {
                        continue;
                    }
                    let (s, u) = if d2 > 0.0 {
                        let dist = d2.sqrt();
                        (contact / dist - 1.0, d)
                    } else {
                        let idj = ids[j];
                        let u = tie_direction(seed, idi.min(idj), idi.max(idj));
                        (if idi < idj { contact } else { -contact }, u)
                    };
                    acc[0] += s * u[0];
                    acc[1] += s * u[1];
                    acc[2] += s * u[2];
                }
            }
            *f = acc;
            let v = vel[k];
            let m_inv = inv_mass[k];
            let f2 = (acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]) * m_inv;
            let v2 = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / m_inv;
            *t = [acc[0] * v[0] + acc[1] * v[1] + acc[2] * v[2], f2, v2];
            Overlaps {
                max_overlap: worst,
                pairs,
                max_force2: f2,
                max_vel2: v2,
            }
        })
        .reduce(Overlaps::default, Overlaps::merge)
}
