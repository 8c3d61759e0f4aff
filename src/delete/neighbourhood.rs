//! The cell-major conflict kernel of the deletion stages.
//!
//! A cell's neighbourhood (the up to 27 cells around it, periodic images
//! placed next to it) is gathered once into contiguous arrays and reused
//! for every candidate of the cell. Coordinates are exact lattice units of
//! `h / 65536` relative to the cell's lower corner (integers held in f64),
//! so a separation is an exact integer times the lattice step: the test of
//! pair (i, j) gives the same bits from either side, in any cell frame, on
//! any rank. The test itself is branch-free over the gathered arrays.

use crate::candidates::Candidates;
use crate::insert::{particle_id, OFFSET_BITS};
use crate::particles::{CellRows, Radii};
use crate::plan::Plan;

/// One lattice unit in cell edges.
const UNIT: f64 = (1u64 << OFFSET_BITS) as f64;

/// What decides a conflict: overlaps up to `threshold` of the smaller
/// radius are tolerated.
#[derive(Debug, Clone, Copy)]
pub struct Reach {
    /// Lattice step along each axis (`h / 65536`).
    pub step: [f64; 3],
    pub threshold: f64,
}

/// The gathered neighbourhood of one cell.
#[derive(Debug, Default)]
pub struct Neighbourhood {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    r: Vec<f64>,
    row: Vec<u32>,
    id: Vec<u64>,
    /// Entries of the centre cell.
    centre: std::ops::Range<usize>,
    hits: Vec<u32>,
}

/// The conflicts of one candidate: (row, id) of each, in gather order.
pub struct Conflicts<'a> {
    nb: &'a Neighbourhood,
    hits: &'a [u32],
}

impl<'a> Conflicts<'a> {
    /// (row, id) of every conflicting candidate.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = (usize, u64)> + 'a {
        let nb = self.nb;
        self.hits
            .iter()
            .map(move |&e| (nb.row[e as usize] as usize, nb.id[e as usize]))
    }

    /// Number of conflicts.
    pub fn len(&self) -> usize {
        self.hits.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.hits.is_empty()
    }
}

/// Neighbour coordinates of `c` along `axis` with their offset in cells
/// (-1, 0, +1), wrapped on periodic axes. A periodic axis of one cell lists
/// only the cell itself; one of two cells lists the other at both offsets
/// (at most one image is within reach).
fn axis_neighbours(plan: &Plan, axis: usize, c: usize) -> ([(usize, i64); 3], usize) {
    let g = &plan.grid;
    let n = g.n[axis];
    let wrap = g.periodic[axis] && n > 1;
    let mut out = [(c, 0i64); 3];
    let mut len = 1;
    if c > 0 {
        out[len] = (c - 1, -1);
        len += 1;
    } else if wrap {
        out[len] = (n - 1, -1);
        len += 1;
    }
    if c + 1 < n {
        out[len] = (c + 1, 1);
        len += 1;
    } else if wrap {
        out[len] = (0, 1);
        len += 1;
    }
    (out, len)
}

impl Neighbourhood {
    /// Gathers the neighbourhood of local cell `c` from `store`, skipping
    /// cells not held here.
    pub fn gather(&mut self, plan: &Plan, store: &Candidates, c: usize) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.r.clear();
        self.row.clear();
        self.id.clear();
        let g = &plan.grid;
        let cc = plan.coords_of_local(c);
        let (nx, lx) = axis_neighbours(plan, 0, cc[0]);
        let (ny, ly) = axis_neighbours(plan, 1, cc[1]);
        let (nz, lz) = axis_neighbours(plan, 2, cc[2]);
        for &(x, ox) in &nx[..lx] {
            for &(y, oy) in &ny[..ly] {
                for &(z, oz) in &nz[..lz] {
                    let Some(l) = plan.local_of_coords([x, y, z]) else {
                        continue;
                    };
                    let rows = store.cell(l);
                    let first = self.row.len();
                    let key = g.index([x, y, z]);
                    let base = [ox as f64 * UNIT, oy as f64 * UNIT, oz as f64 * UNIT];
                    // Exact-size extends, one array at a time: tight loops.
                    let q = &store.offset[rows.clone()];
                    self.x.extend(q.iter().map(|q| base[0] + q[0] as f64));
                    self.y.extend(q.iter().map(|q| base[1] + q[1] as f64));
                    self.z.extend(q.iter().map(|q| base[2] + q[2] as f64));
                    self.row.extend(rows.clone().map(|i| i as u32));
                    self.id
                        .extend((0..rows.len() as u64).map(|k| particle_id(key, k)));
                    if let Radii::PerParticle(v) = &store.radius {
                        self.r.extend_from_slice(&v[rows]);
                    }
                    if (ox, oy, oz) == (0, 0, 0) {
                        self.centre = first..self.row.len();
                    }
                }
            }
        }
        self.hits.resize(self.row.len(), 0);
    }

    /// Entries of the centre cell: `entry - centre().start` is the row's
    /// index within the cell.
    pub fn centre(&self) -> std::ops::Range<usize> {
        self.centre.clone()
    }

    /// Row and id of entry `e`.
    #[inline]
    pub fn entry(&self, e: usize) -> (usize, u64) {
        (self.row[e] as usize, self.id[e])
    }

    /// The candidates that overlap entry `e` by more than the threshold.
    #[inline]
    pub fn conflicts(&mut self, e: usize, reach: &Reach, radius: &Radii) -> Conflicts<'_> {
        let n = match radius {
            Radii::Uniform(r) => {
                let lim = (2.0 - reach.threshold) * r;
                self.scan(e, reach.step, |_, _| lim * lim)
            }
            Radii::PerParticle(_) => {
                let t = reach.threshold;
                let ri = self.r[e];
                let r = std::mem::take(&mut self.r);
                let n = self.scan(e, reach.step, |j, _| {
                    let rj = r[j];
                    let lim = ri + rj - t * ri.min(rj);
                    lim * lim
                });
                self.r = r;
                n
            }
        };
        Conflicts {
            nb: self,
            hits: &self.hits[..n],
        }
    }

    /// Writes the entries within `limit2(j, e)` (squared distance) of entry
    /// `e` to `hits` and returns how many there are. Branch-free: every
    /// entry is stored, and the count advances only on a hit.
    #[inline(always)]
    fn scan(&mut self, e: usize, step: [f64; 3], limit2: impl Fn(usize, usize) -> f64) -> usize {
        let n = self.row.len();
        let (xs, ys, zs) = (&self.x[..n], &self.y[..n], &self.z[..n]);
        let hits = &mut self.hits[..n];
        let (xi, yi, zi) = (xs[e], ys[e], zs[e]);
        let mut count = 0;
        for j in 0..n {
            let dx = (xs[j] - xi) * step[0];
            let dy = (ys[j] - yi) * step[1];
            let dz = (zs[j] - zi) * step[2];
            let d2 = dx * dx + dy * dy + dz * dz;
            let hit = (d2 < limit2(j, e)) & (j != e);
            hits[count.min(n - 1)] = j as u32;
            count += hit as usize;
        }
        count
    }
}
