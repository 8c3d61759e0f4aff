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
/// Entries tested together (a bit mask each): a fixed-length inner loop
/// the compiler turns into vector instructions.
const BLOCK: usize = 8;
/// A padding coordinate beyond any reach.
const FAR: f64 = 1e30;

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
    /// Which gathered cell each entry comes from (index into `segments`).
    segment: Vec<u8>,
    /// (global cell index, first row) of each gathered cell.
    segments: Vec<(u64, u32)>,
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
        self.hits.iter().map(move |&e| nb.entry(e as usize))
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
        self.segment.clear();
        self.segments.clear();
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
                    for (out, (q, b)) in [&mut self.x, &mut self.y, &mut self.z]
                        .into_iter()
                        .zip(store.offset.iter().zip(base))
                    {
                        out.extend(q[rows.clone()].iter().map(|&q| b + q as f64));
                    }
                    self.row.extend(rows.clone().map(|i| i as u32));
                    let seg = self.segments.len() as u8;
                    self.segments.push((key, rows.start as u32));
                    self.segment.extend(std::iter::repeat_n(seg, rows.len()));
                    if let Radii::PerParticle(v) = &store.radius {
                        self.r.extend_from_slice(&v[rows]);
                    }
                    if (ox, oy, oz) == (0, 0, 0) {
                        self.centre = first..self.row.len();
                    }
                }
            }
        }
        // Pad to whole blocks with entries beyond any reach.
        let n = self.row.len();
        let padded = n.div_ceil(BLOCK) * BLOCK;
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v.resize(padded, FAR);
        }
        if !self.r.is_empty() {
            self.r.resize(padded, 0.0);
        }
        if self.hits.len() < n {
            self.hits.resize(n, 0);
        }
    }

    /// Entries of the centre cell: `entry - centre().start` is the row's
    /// index within the cell.
    pub fn centre(&self) -> std::ops::Range<usize> {
        self.centre.clone()
    }

    /// Row and id of entry `e`.
    #[inline]
    pub fn entry(&self, e: usize) -> (usize, u64) {
        let row = self.row[e];
        let (key, first) = self.segments[self.segment[e] as usize];
        (row as usize, particle_id(key, (row - first) as u64))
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
    /// `e` to `hits` and returns how many there are. Blocks of `BLOCK`
    /// entries are tested without branches into a bit mask; only the hits
    /// are then written out.
    #[inline(always)]
    fn scan(&mut self, e: usize, step: [f64; 3], limit2: impl Fn(usize, usize) -> f64) -> usize {
        let n = self.row.len();
        let padded = self.x.len();
        let (xi, yi, zi) = (self.x[e], self.y[e], self.z[e]);
        let mut count = 0;
        for base in (0..padded).step_by(BLOCK) {
            let xs: &[f64; BLOCK] = self.x[base..base + BLOCK].try_into().unwrap();
            let ys: &[f64; BLOCK] = self.y[base..base + BLOCK].try_into().unwrap();
            let zs: &[f64; BLOCK] = self.z[base..base + BLOCK].try_into().unwrap();
            let mut mask = 0u32;
            for k in 0..BLOCK {
                let dx = (xs[k] - xi) * step[0];
                let dy = (ys[k] - yi) * step[1];
                let dz = (zs[k] - zi) * step[2];
                let d2 = dx * dx + dy * dy + dz * dz;
                mask |= ((d2 < limit2(base + k, e)) as u32) << k;
            }
            if (base..base + BLOCK).contains(&e) {
                mask &= !(1 << (e - base));
            }
            while mask != 0 {
                let k = mask.trailing_zeros() as usize;
                self.hits[count] = (base + k) as u32;
                count += 1;
                mask &= mask - 1;
            }
        }
        debug_assert!(count <= n);
        count
    }
}
