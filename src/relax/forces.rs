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
}

/// The minimum-image separation of `CellGrid::delta`, bit for bit, written
/// with selects instead of branches so that loops over it vectorise and do
/// not mispredict.
#[derive(Debug, Clone, Copy)]
pub(super) struct MinImage {
    len: [f64; 3],
    half: [f64; 3],
    periodic: [bool; 3],
}

impl MinImage {
    pub(super) fn new(grid: &crate::grid::CellGrid) -> Self {
        MinImage {
            len: grid.len,
            half: grid.len.map(|l| 0.5 * l),
            periodic: grid.periodic,
        }
    }

    /// `b - a` under the minimum-image convention on periodic axes.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // four arrays indexed by axis
    pub(super) fn delta(&self, a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
        let mut d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        for k in 0..3 {
            let (x, l, h) = (d[k], self.len[k], self.half[k]);
            let down = if self.periodic[k] && x > h { l } else { 0.0 };
            let up = if self.periodic[k] && x < -h { l } else { 0.0 };
            d[k] = x - down + up;
        }
        d
    }
}

/// Candidate columns: centre, reach (inflated radius plus skin), index.
#[derive(Default)]
struct Near {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    reach: Vec<f64>,
    j: Vec<u32>,
}

impl Near {
    fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.reach.clear();
        self.j.clear();
    }

    fn push(&mut self, p: [f64; 3], reach: f64, j: u32) {
        self.x.push(p[0]);
        self.y.push(p[1]);
        self.z.push(p[2]);
        self.reach.push(reach);
        self.j.push(j);
    }

    fn len(&self) -> usize {
        self.j.len()
    }
}

/// Builds the list from exactly binned positions.
pub(super) fn build_list(
    plan: &Plan,
    particles: &Particles,
    pos: &[[f64; 3]],
    geo: &Geometry,
) -> NeighbourList {
    match &particles.radius {
        Radii::Uniform(r) => {
            let r = *r;
            build_list_with(plan, particles, pos, geo, move |_| r)
        }
        Radii::PerParticle(v) => build_list_with(plan, particles, pos, geo, |i| v[i]),
    }
}

#[allow(clippy::needless_range_loop)] // particle indices address several columns
fn build_list_with(
    plan: &Plan,
    particles: &Particles,
    pos: &[[f64; 3]],
    geo: &Geometry,
    radius: impl Fn(usize) -> f64 + Sync,
) -> NeighbourList {
    let cells = plan.owned_cells();
    let image = MinImage::new(&plan.grid);
    let inflate = geo.inflate;
    // Work items of about `grain` particles: runs of whole cells, or part of
    // one crowded cell (a few huge spheres make cells of thousands). The
    // concatenation is in cell and store order whatever the split.
    let owned = particles.cells(cells.clone());
    let grain = (owned.len() / (64 * rayon::current_num_threads().max(1))).clamp(64, 1024);
    let mut items: Vec<(std::ops::Range<usize>, std::ops::Range<usize>)> = Vec::new();
    let mut first = cells.start;
    for c in cells.clone() {
        let cell = particles.cell(c);
        if cell.len() > grain {
            if first < c {
                items.push((first..c, particles.cells(first..c)));
            }
            for s in cell.clone().step_by(grain) {
                items.push((c..c + 1, s..(s + grain).min(cell.end)));
            }
            first = c + 1;
        } else if particles.cells(first..c + 1).len() >= grain {
            items.push((first..c + 1, particles.cells(first..c + 1)));
            first = c + 1;
        }
    }
    if first < cells.end {
        items.push((first..cells.end, particles.cells(first..cells.end)));
    }
    let parts: Vec<(Vec<u32>, Vec<u32>)> = items
        .into_par_iter()
        .map(|(range, members)| {
            let mut counts = Vec::new();
            let mut idx: Vec<u32> = Vec::new();
            // The candidates of one cell's neighbourhood, gathered once for
            // all the particles of the cell, as columns so that the distance
            // test vectorises.
            let mut near = Near::default();
            let mut keep: Vec<bool> = Vec::new();
            for c in range {
                near.clear();
                for &nc in plan.neighbour_cells(c).as_slice() {
                    for j in particles.cell(nc as usize) {
                        let rj = radius(j);
                        near.push(pos[j], rj * inflate + geo.skin(rj), j as u32);
                    }
                }
                keep.resize(near.len(), false);
                let cell = particles.cell(c);
                for i in cell.start.max(members.start)..cell.end.min(members.end) {
                    let pi = pos[i];
                    let ri = radius(i) * inflate + geo.skin(radius(i));
                    for (q, k) in keep.iter_mut().enumerate() {
                        let d = image.delta(&pi, &[near.x[q], near.y[q], near.z[q]]);
                        let reach = ri + near.reach[q];
                        *k = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < reach * reach;
                    }
                    let before = idx.len();
                    idx.extend(
                        near.j
                            .iter()
                            .zip(&keep)
                            .filter(|&(&j, &k)| k & (j as usize != i))
                            .map(|(&j, _)| j),
                    );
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
    let image = MinImage::new(&plan.grid);
    let owned = work.owned.clone();
    let n = owned.len();
    work.force.resize(n, [0.0; 3]);
    work.terms.resize(n, [0.0; 3]);
    let (pos, list, vel, inv_mass) = (&work.pos, &work.list, &work.vel, &work.inv_mass);
    let near_face = &work.near_face;
    let pair = PairLaw {
        pos,
        ids: &particles.id,
        inflate: geo.inflate,
        seed,
        radius: &radius,
    };
    work.force
        .par_iter_mut()
        .zip(work.terms.par_iter_mut())
        .enumerate()
        .with_min_len(512)
        .map(|(k, (f, t))| {
            let i = owned.start + k;
            // Away from periodic faces no pair needs the minimum image.
            let (acc, worst, pairs) = if near_face[k] {
                pair.particle::<MONO>(i, list.of(k), |a, b| image.delta(a, b))
            } else {
                pair.particle::<MONO>(i, list.of(k), |a, b| {
                    [b[0] - a[0], b[1] - a[1], b[2] - a[2]]
                })
            };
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

/// The pair force and overlap figures of one particle.
struct PairLaw<'a, R> {
    pos: &'a [[f64; 3]],
    ids: &'a [u64],
    inflate: f64,
    seed: u64,
    radius: &'a R,
}

impl<R: Fn(usize) -> f64> PairLaw<'_, R> {
    /// Force on held particle `i` from the candidates `list` (separations by
    /// `delta(from, to)`), its largest real overlap (relative) and the
    /// overlapping pairs it counts (those with a larger id).
    #[inline(always)]
    fn particle<const MONO: bool>(
        &self,
        i: usize,
        list: &[u32],
        delta: impl Fn(&[f64; 3], &[f64; 3]) -> [f64; 3],
    ) -> ([f64; 3], f64, u64) {
        let (pos, ids, radius, inflate) = (self.pos, self.ids, self.radius, self.inflate);
        let (pi, ri, idi) = (pos[i], radius(i), ids[i]);
        // Branch-free over the candidates: while overlaps are large about
        // half of them touch, a coin flip for a branch predictor. A
        // coincident pair (d = 0) spoils this sum and takes the slow path.
        let mut acc = [0.0f64; 3];
        let mut worst = 0.0f64;
        let mut nearest = f64::INFINITY;
        let mut pairs = 0u64;
        let mut coincident = false;
        for &j in list {
            let j = j as usize;
            let rj = radius(j);
            let d = delta(&pos[j], &pi);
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
            for &j in list {
                let j = j as usize;
                let contact = (ri + radius(j)) * inflate;
                let d = delta(&pos[j], &pi);
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if d2 >= contact * contact {
                    continue;
                }
                let (s, u) = if d2 > 0.0 {
                    let dist = d2.sqrt();
                    (contact / dist - 1.0, d)
                } else {
                    let idj = ids[j];
                    let u = tie_direction(self.seed, idi.min(idj), idi.max(idj));
                    (if idi < idj { contact } else { -contact }, u)
                };
                acc[0] += s * u[0];
                acc[1] += s * u[1];
                acc[2] += s * u[2];
            }
        }
        (acc, worst, pairs)
    }
}
