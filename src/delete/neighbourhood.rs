//! The cell-major conflict kernel of the deletion stages.
//!
//! A cell's neighbourhood (the up to 27 cells around it, periodic images
//! placed next to it) is gathered once into contiguous arrays and reused
//! for every candidate of the cell. Coordinates are exact lattice units of
//! `h / 65536` relative to the cell's lower corner (integers held in f64),
//! so a separation is an exact integer times the lattice step: the test of
//! pair (i, j) gives the same bits from either side, in any cell frame, on
//! any rank. The test itself is branch-free over the gathered arrays.

use crate::candidates::{CandidateRadii, Candidates};
use crate::insert::{particle_id, OFFSET_BITS};
use crate::particles::CellRows;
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
    /// The CPU has AVX2: the distance test runs compiled for it (the same
    /// bits: no fused operations).
    pub avx2: bool,
}

impl Reach {
    /// The reach of lattice steps `step` and tolerated overlap `threshold`.
    pub fn new(step: [f64; 3], threshold: f64) -> Self {
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2 = false;
        Reach {
            step,
            threshold,
            avx2,
        }
    }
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
    /// Gathered entries (the arrays are longer: padding and spare room).
    len: usize,
    /// Entries of the centre cell.
    centre: std::ops::Range<usize>,
    hits: Vec<u32>,
    /// Scratch of the level search ([`super::levels`]): runs of cells and
    /// hits in level order.
    level_runs: Vec<(usize, usize)>,
    level_hits: Vec<u32>,
}

/// The conflicts of one candidate: (row, id) of each, in gather order (the
/// order is not the same on every rank: use them as a set).
pub struct Conflicts<'a> {
    row: &'a [u32],
    id: &'a [u64],
    hits: &'a [u32],
}

impl<'a> Conflicts<'a> {
    /// The conflicts at entries `hits` of the arrays `row` and `id`.
    #[inline]
    pub fn new(row: &'a [u32], id: &'a [u64], hits: &'a [u32]) -> Self {
        Conflicts { row, id, hits }
    }

    /// (row, id) of every conflicting candidate.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = (usize, u64)> + 'a {
        let (row, id) = (self.row, self.id);
        self.hits
            .iter()
            .map(move |&e| (row[e as usize] as usize, id[e as usize]))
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

/// Neighbouring cells along the fastest axis, as runs of consecutive cells
/// (consecutive rows): one run, or two where the axis wraps.
struct Runs {
    runs: [Run; 3],
    len: usize,
}

#[derive(Debug, Clone, Copy, Default)]
struct Run {
    /// Coordinate of the run's first cell.
    first: usize,
    /// Cells in the run (1 to 3).
    len: usize,
    /// Image offset (-1, 0, +1) of each cell.
    offset: [i64; 3],
    /// Which cell of the run is the centre, if any.
    centre: Option<usize>,
}

impl Runs {
    fn along(plan: &Plan, axis: usize, c: usize) -> Self {
        let (mut cells, len) = axis_neighbours(plan, axis, c);
        cells[..len].sort_by_key(|&(x, _)| x);
        let mut runs = [Run::default(); 3];
        let mut n = 0;
        for (k, &(x, o)) in cells[..len].iter().enumerate() {
            let extends = k > 0 && x == cells[k - 1].0 + 1;
            if !extends {
                runs[n] = Run {
                    first: x,
                    ..Run::default()
                };
                n += 1;
            }
            let run = &mut runs[n - 1];
            run.offset[run.len] = o;
            if o == 0 {
                run.centre = Some(run.len);
            }
            run.len += 1;
        }
        Runs { runs, len: n }
    }

    fn iter(&self) -> impl Iterator<Item = &Run> {
        self.runs[..self.len].iter()
    }
}

impl Neighbourhood {
    /// Gathers the rows of the neighbourhood of local cell `c` for which
    /// `include(row)` holds, skipping cells not held here.
    ///
    /// The neighbourhood is read as up to nine lines along the grid's
    /// fastest axis, where neighbouring cells are neighbouring rows: each
    /// line's rows are tested in one tight loop without a branch, and only
    /// the included ones are then converted (most of what the later passes
    /// of a deletion would read is already deleted).
    pub fn gather(
        &mut self,
        plan: &Plan,
        store: &Candidates,
        c: usize,
        include: impl Fn(usize) -> bool,
    ) {
        let g = &plan.grid;
        let [a, b, d] = g.order;
        let cc = plan.coords_of_local(c);
        let (na, la) = axis_neighbours(plan, a, cc[a]);
        let (nb, lb) = axis_neighbours(plan, b, cc[b]);
        let runs = Runs::along(plan, d, cc[d]);
        let per_particle = store.radius.coded();
        let mut n = 0;
        self.centre = 0..0;
        for &(xa, oa) in &na[..la] {
            for &(xb, ob) in &nb[..lb] {
                let mut line = [0; 3];
                line[a] = xa;
                line[b] = xb;
                let Some(first_cell) = plan.local_of_coords(line) else {
                    continue;
                };
                let first_key = g.index(line);
                let mut base = [0.0; 3];
                base[a] = oa as f64 * UNIT;
                base[b] = ob as f64 * UNIT;
                for run in runs.iter() {
                    let cells = first_cell + run.first..first_cell + run.first + run.len;
                    let rows = store.cell_start[cells.start] as usize
                        ..store.cell_start[cells.end] as usize;
                    self.reserve(n + rows.len() + BLOCK);
                    // Cell by cell: the included rows, then their entries
                    // from the cell's own corner and first id (an id is its
                    // cell's key and its place in the cell).
                    for (k, cell) in cells.enumerate() {
                        let own = store.cell(cell);
                        let start = n;
                        for i in own.clone() {
                            self.row[n] = i as u32;
                            n += include(i) as usize;
                        }
                        let mut at = base;
                        at[d] = run.offset[k] as f64 * UNIT;
                        let id0 = particle_id(first_key + (run.first + k) as u64, 0)
                            .wrapping_sub(own.start as u64);
                        let rows = &self.row[start..n];
                        let [ox, oy, oz] = &store.offset;
                        let out = (self.x[start..n].iter_mut())
                            .zip(&mut self.y[start..n])
                            .zip(&mut self.z[start..n])
                            .zip(&mut self.id[start..n]);
                        for (&i, (((x, y), z), id)) in rows.iter().zip(out) {
                            let i = i as usize;
                            *x = at[0] + ox[i] as f64;
                            *y = at[1] + oy[i] as f64;
                            *z = at[2] + oz[i] as f64;
                            *id = id0.wrapping_add(i as u64);
                        }
                        if let Some(v) = per_particle {
                            for (r, &i) in self.r[start..n].iter_mut().zip(rows) {
                                *r = v.get(i as usize);
                            }
                        }
                        if (oa, ob, run.centre) == (0, 0, Some(k)) {
                            self.centre = start..n;
                        }
                    }
                }
            }
        }
        self.len = n;
        // Pad to a whole block with entries beyond any reach.
        let padded = n.div_ceil(BLOCK) * BLOCK;
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v[n..padded].fill(FAR);
        }
        if per_particle.is_some() {
            self.r[n..padded].fill(0.0);
        }
    }

    /// Room for `n` entries in every array.
    fn reserve(&mut self, n: usize) {
        if self.row.len() < n {
            let n = n.max(2 * self.row.len());
            for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.r] {
                v.resize(n, FAR);
            }
            self.row.resize(n, 0);
            self.id.resize(n, 0);
            self.hits.resize(n, 0);
        }
    }

    /// Entries of the centre cell, in row order.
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
    pub fn conflicts(&mut self, e: usize, reach: &Reach, radius: &CandidateRadii) -> Conflicts<'_> {
        let n = match radius {
            CandidateRadii::Uniform(r) => {
                let lim = (2.0 - reach.threshold) * r;
                #[cfg(target_arch = "x86_64")]
                if reach.avx2 {
                    // SAFETY: the CPU has AVX2.
                    unsafe { self.scan_uniform_avx2(e, reach.step, lim * lim) }
                } else {
                    self.scan_for(reach, e, |_, _| lim * lim)
                }
                #[cfg(not(target_arch = "x86_64"))]
                self.scan_for(reach, e, |_, _| lim * lim)
            }
            CandidateRadii::Coded { .. } => {
                let t = reach.threshold;
                let ri = self.r[e];
                let r = std::mem::take(&mut self.r);
                let n = self.scan_for(reach, e, |j, _| {
                    let rj = r[j];
                    let lim = ri + rj - t * ri.min(rj);
                    lim * lim
                });
                self.r = r;
                n
            }
        };
        Conflicts {
            row: &self.row,
            id: &self.id,
            hits: &self.hits[..n],
        }
    }

    /// The level search's scratch: runs and hits.
    #[inline]
    pub fn level_scratch(&mut self) -> (&mut Vec<(usize, usize)>, &mut Vec<u32>) {
        (&mut self.level_runs, &mut self.level_hits)
    }

    /// [`Neighbourhood::scan`], compiled for AVX2 when `reach` says the CPU
    /// has it.
    #[inline(always)]
    fn scan_for(&mut self, reach: &Reach, e: usize, limit2: impl Fn(usize, usize) -> f64) -> usize {
        #[cfg(target_arch = "x86_64")]
        if reach.avx2 {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.scan_avx2(e, reach.step, limit2) };
        }
        self.scan(e, reach.step, limit2)
    }

    /// [`Neighbourhood::scan`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn scan_avx2(
        &mut self,
        e: usize,
        step: [f64; 3],
        limit2: impl Fn(usize, usize) -> f64,
    ) -> usize {
        self.scan(e, step, limit2)
    }

    /// Writes the entries of block `base` set in `mask` (entry `e` aside)
    /// to `hits` from `count` on, and returns the new count.
    #[inline(always)]
    fn take_hits(&mut self, mut count: usize, e: usize, base: usize, mut mask: u32) -> usize {
        if (base..base + BLOCK).contains(&e) {
            mask &= !(1 << (e - base));
        }
        while mask != 0 {
            let k = mask.trailing_zeros() as usize;
            self.hits[count] = (base + k) as u32;
            count += 1;
            mask &= mask - 1;
        }
        count
    }

    /// [`Neighbourhood::scan`] of one radius (the squared limit `lim2`) in
    /// AVX2 lanes, four entries at a time: the same operations in the same
    /// order as the portable test, so the same bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn scan_uniform_avx2(&mut self, e: usize, step: [f64; 3], lim2: f64) -> usize {
        use std::arch::x86_64::*;
        let n = self.len;
        let padded = n.div_ceil(BLOCK) * BLOCK;
        let centre = [self.x[e], self.y[e], self.z[e]].map(|c| _mm256_set1_pd(c));
        let steps = step.map(|s| _mm256_set1_pd(s));
        let lim = _mm256_set1_pd(lim2);
        let mut count = 0;
        for base in (0..padded).step_by(BLOCK) {
            let mut mask = 0u32;
            for half in 0..2 {
                let at = base + 4 * half;
                let d = [&self.x, &self.y, &self.z].map(|v| &v[at..at + 4]);
                let mut sq = [_mm256_setzero_pd(); 3];
                for k in 0..3 {
                    // SAFETY: `d[k]` holds four f64.
                    let v = unsafe { _mm256_loadu_pd(d[k].as_ptr()) };
                    let dk = _mm256_mul_pd(_mm256_sub_pd(v, centre[k]), steps[k]);
                    sq[k] = _mm256_mul_pd(dk, dk);
                }
                let d2 = _mm256_add_pd(_mm256_add_pd(sq[0], sq[1]), sq[2]);
                let below = _mm256_cmp_pd::<_CMP_LT_OQ>(d2, lim);
                mask |= (_mm256_movemask_pd(below) as u32) << (4 * half);
            }
            count = self.take_hits(count, e, base, mask);
        }
        count
    }

    /// Writes the entries within `limit2(j, e)` (squared distance) of entry
    /// `e` to `hits` and returns how many there are. Blocks of `BLOCK`
    /// entries are tested without branches into a bit mask; only the hits
    /// are then written out.
    #[inline(always)]
    fn scan(&mut self, e: usize, step: [f64; 3], limit2: impl Fn(usize, usize) -> f64) -> usize {
        let n = self.len;
        let padded = n.div_ceil(BLOCK) * BLOCK;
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
            count = self.take_hits(count, e, base, mask);
        }
        debug_assert!(count <= n);
        count
    }
}
