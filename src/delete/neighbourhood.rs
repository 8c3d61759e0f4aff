//! The cell-major conflict kernel of the deletion stages.
//!
//! A cell's neighbourhood (the up to 27 cells around it, periodic images
//! placed next to it) is gathered once into contiguous arrays and reused
//! for every candidate of the cell. Coordinates are exact lattice units of
//! `h / 65536` relative to the cell's lower corner (integers held in f64),
//! so a separation is an exact integer times the lattice step: the test of
//! pair (i, j) gives the same bits from either side, in any cell frame, on
//! any rank. The test itself is branch-free over the gathered arrays.

use super::row_scan::RowScan;
use crate::candidates::{CandidateRadii, Candidates};
use crate::insert::{particle_id, OFFSET_BITS};
use crate::plan::Plan;

mod hits;
use hits::{Count, Hits, Visit};

/// One lattice unit in cell edges.
pub(super) const UNIT: f64 = (1u64 << OFFSET_BITS) as f64;
/// Entries tested together (a bit mask each): a fixed-length inner loop
/// the compiler turns into vector instructions.
pub(super) const BLOCK: usize = 8;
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
    pub(super) x: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) r: Vec<f64>,
    pub(super) row: Vec<u32>,
    pub(super) id: Vec<u64>,
    /// Gathered entries (the arrays are longer: padding and spare room).
    pub(super) len: usize,
    /// Entries of the centre cell.
    pub(super) centre: std::ops::Range<usize>,
    /// What a slid gather holds ([`super::window`]); None after a plain
    /// gather.
    pub(super) window: Option<super::window::Window>,
    hits: Vec<u32>,
    /// Scratch of the level search ([`super::levels`]): the rows and ids
    /// of a candidate's conflicts.
    level_rows: Vec<u32>,
    level_ids: Vec<u64>,
    /// Scratch of the searches without a gather.
    row_scan: RowScan,
    /// The uniform scans run in AVX-512.
    #[cfg_attr(
        not(all(target_arch = "x86_64", target_feature = "avx2")),
        allow(dead_code)
    )]
    pub(super) avx512: Avx512,
}

/// Whether the CPU runs the AVX-512 kernels (found once, at construction).
#[derive(Debug, Clone, Copy)]
#[cfg_attr(
    not(all(target_arch = "x86_64", target_feature = "avx2")),
    allow(dead_code)
)]
pub(super) struct Avx512(pub(super) bool);

impl Default for Avx512 {
    fn default() -> Self {
        Avx512(super::row_scan::avx512_available())
    }
}

/// The conflicts of one candidate: (row, id) of each, in gather order (the
/// order is not the same on every rank: use them as a set).
#[derive(Clone, Copy)]
pub struct Conflicts<'a> {
    row: &'a [u32],
    id: &'a [u64],
    /// Entries of `row` and `id` that conflict; None: all of them.
    hits: Option<&'a [u32]>,
}

impl<'a> Conflicts<'a> {
    /// The conflicts at entries `hits` of the arrays `row` and `id`.
    #[inline]
    pub fn new(row: &'a [u32], id: &'a [u64], hits: &'a [u32]) -> Self {
        Conflicts {
            row,
            id,
            hits: Some(hits),
        }
    }

    /// Every entry of the arrays `row` and `id` (of one length).
    #[inline]
    pub fn listed(row: &'a [u32], id: &'a [u64]) -> Self {
        debug_assert_eq!(row.len(), id.len());
        Conflicts {
            row,
            id,
            hits: None,
        }
    }

    /// (row, id) of every conflicting candidate.
    #[inline]
    pub fn iter(&self) -> impl Iterator<Item = (usize, u64)> + 'a {
        let (row, id, hits) = (self.row, self.id, self.hits);
        (0..self.len()).map(move |k| {
            let e = hits.map_or(k, |h| h[k] as usize);
            (row[e] as usize, id[e])
        })
    }

    /// Number of conflicts.
    pub fn len(&self) -> usize {
        self.hits.map_or(self.row.len(), |h| h.len())
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Neighbour coordinates of `c` along `axis` with their offset in cells
/// (-1, 0, +1), wrapped on periodic axes. A periodic axis of one cell lists
/// only the cell itself; one of two cells lists the other at both offsets
/// (at most one image is within reach).
pub(super) fn axis_neighbours(plan: &Plan, axis: usize, c: usize) -> ([(usize, i64); 3], usize) {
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

/// Calls `f(first_cell, first_key, [oa, ob])` for each line of the
/// neighbourhood of the cell at `cc` held here: the local index and global
/// key of the line's first cell along the fastest axis and its image
/// offsets in cells along the other two (`order[0]`, `order[1]`).
#[inline(always)]
pub(super) fn for_each_line(plan: &Plan, cc: [usize; 3], mut f: impl FnMut(usize, u64, [i64; 2])) {
    let g = &plan.grid;
    let [a, b, d] = g.order;
    let (na, la) = axis_neighbours(plan, a, cc[a]);
    let (nb, lb) = axis_neighbours(plan, b, cc[b]);
    for &(xa, oa) in &na[..la] {
        // `Plan::local_of_coords` and `CellGrid::index` of the line's
        // first cell, by axis (an array built for them went through the
        // stack and stalled the loads after it).
        let Some(slot) = plan.slot_of(xa) else {
            continue;
        };
        for &(xb, ob) in &nb[..lb] {
            let first_cell = (slot * g.n[b] + xb) * g.n[d];
            let first_key = (xa as u64 * g.n[b] as u64 + xb as u64) * g.n[d] as u64;
            f(first_cell, first_key, [oa, ob]);
        }
    }
}

/// Neighbouring cells along the fastest axis, as runs of consecutive cells
/// (consecutive rows): one run, or two where the axis wraps.
pub(super) struct Runs {
    runs: [Run; 3],
    len: usize,
}

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Run {
    /// Coordinate of the run's first cell.
    pub(super) first: usize,
    /// Cells in the run (1 to 3).
    pub(super) len: usize,
    /// Image offset (-1, 0, +1) of each cell.
    pub(super) offset: [i64; 3],
    /// Which cell of the run is the centre, if any.
    centre: Option<usize>,
}

impl Runs {
    pub(super) fn along(plan: &Plan, axis: usize, c: usize) -> Self {
        // Inside the grid: one run of three cells, no wrap (the usual
        // case, without the sort below).
        if c > 0 && c + 1 < plan.grid.n[axis] {
            let run = Run {
                first: c - 1,
                len: 3,
                offset: [-1, 0, 1],
                centre: Some(1),
            };
            return Runs {
                runs: [run, Run::default(), Run::default()],
                len: 1,
            };
        }
        Self::sorted(plan, axis, c)
    }

    /// [`Runs::along`] from the cells' neighbours sorted by coordinate.
    fn sorted(plan: &Plan, axis: usize, c: usize) -> Self {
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

    pub(super) fn iter(&self) -> impl Iterator<Item = &Run> {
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
        let runs = Runs::along(plan, d, cc[d]);
        self.len = 0;
        self.centre = 0..0;
        self.window = None;
        for_each_line(plan, cc, |first_cell, first_key, [oa, ob]| {
            let mut base = [0.0; 3];
            base[a] = oa as f64 * UNIT;
            base[b] = ob as f64 * UNIT;
            for run in runs.iter() {
                let cells = first_cell + run.first..first_cell + run.first + run.len;
                let rows =
                    store.cell_start[cells.start] as usize..store.cell_start[cells.end] as usize;
                // Row boundaries of the run's cells: an entry's cell is
                // the number of boundaries at or below its row.
                let bound = |k: usize| store.cell_start[cells.start + k.min(run.len)] as usize;
                let bounds = [bound(1), bound(2)];
                let firsts = [rows.start, bounds[0], bounds[1]];
                // Each cell's image offset and key looked up once, not
                // built per entry.
                let ats: [[f64; 3]; 3] = std::array::from_fn(|k| {
                    let mut at = base;
                    at[d] = run.offset[k] as f64 * UNIT;
                    at
                });
                let ids: [u64; 3] = std::array::from_fn(|k| {
                    particle_id(first_key + (run.first + k) as u64, 0)
                        .wrapping_sub(firsts[k] as u64)
                });
                let start = self.len;
                let n = self.append_rows(store, rows.clone(), bounds, &ats, &ids, &include);
                if let (0, 0, Some(k)) = (oa, ob, run.centre) {
                    let ends = [bounds[0], bounds[1], rows.end];
                    let entries = &self.row[start..n];
                    let lo = entries.partition_point(|&i| (i as usize) < firsts[k]);
                    let hi = entries.partition_point(|&i| (i as usize) < ends[k]);
                    self.centre = start + lo..start + hi;
                }
            }
        });
        self.pad();
    }

    /// Appends the included rows of `rows` (up to three consecutive
    /// cells, the later ones starting at `bounds`) after the entries held,
    /// cell k's entries at image offset `ats[k]` with id base `ids[k]`;
    /// returns the new entry count. Shared by [`Neighbourhood::gather`]
    /// and the slid window.
    pub(super) fn append_rows(
        &mut self,
        store: &Candidates,
        rows: std::ops::Range<usize>,
        bounds: [usize; 2],
        ats: &[[f64; 3]; 3],
        ids: &[u64; 3],
        include: impl Fn(usize) -> bool,
    ) -> usize {
        let start = self.len;
        self.reserve(start + rows.len() + BLOCK);
        let mut n = start;
        for i in rows.clone() {
            self.row[n] = i as u32;
            n += include(i) as usize;
        }
        // Slices of one length each, so the loop checks one bound per
        // entry, not one per array; three slicings, not an array's map,
        // which stayed a call of 52 instructions per cell (callgrind).
        let len = rows.len();
        let o0 = &store.offset[0][rows.clone()];
        let o1 = &store.offset[1][rows.clone()];
        let o2 = &store.offset[2][rows.clone()];
        let entries = self.x[start..n]
            .iter_mut()
            .zip(&mut self.y[start..n])
            .zip(&mut self.z[start..n])
            .zip(&mut self.id[start..n])
            .zip(&self.row[start..n]);
        for ((((x, y), z), id), &i) in entries {
            let i = i as usize;
            let k = (i >= bounds[0]) as usize + (i >= bounds[1]) as usize;
            let q = i - rows.start;
            if q >= len {
                unreachable!("a gathered row is in its run");
            }
            let at = &ats[k];
            *x = at[0] + o0[q] as f64;
            *y = at[1] + o1[q] as f64;
            *z = at[2] + o2[q] as f64;
            // The cell's key in the high bits, the row's index in its
            // cell in the low: `particle_id(key, i - first)`.
            *id = ids[k].wrapping_add(i as u64);
        }
        if let Some(v) = store.radius.coded() {
            for e in start..n {
                self.r[e] = v.get(self.row[e] as usize);
            }
        }
        self.len = n;
        n
    }

    /// Pads the entries to a whole block with entries beyond any reach.
    pub(super) fn pad(&mut self) {
        let n = self.len;
        let padded = n.div_ceil(BLOCK) * BLOCK;
        self.reserve(padded);
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v[n..padded].fill(FAR);
        }
        self.r[n..padded].fill(0.0);
    }

    /// Drops the first `cut` entries, moving the others to the front.
    pub(super) fn drop_front(&mut self, cut: usize) {
        let n = self.len;
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.r] {
            v.copy_within(cut..n, 0);
        }
        self.row.copy_within(cut..n, 0);
        self.id.copy_within(cut..n, 0);
        self.len = n - cut;
    }

    /// Room for `n` entries in every array. The check is inlined (it runs
    /// for every cell a gather appends), the growth is not.
    #[inline]
    pub(super) fn reserve(&mut self, n: usize) {
        if self.row.len() < n {
            self.grow(n);
        }
    }

    #[cold]
    #[inline(never)]
    fn grow(&mut self, n: usize) {
        let n = n.max(2 * self.row.len());
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.r] {
            v.resize(n, FAR);
        }
        self.row.resize(n, 0);
        self.id.resize(n, 0);
        self.hits.resize(n, 0);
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
        let mut hits = std::mem::take(&mut self.hits);
        let mut n = 0;
        let write = |j: usize| {
            hits[n] = j as u32;
            n += 1;
            false
        };
        self.scan_reach(e, reach, radius, Visit(write));
        self.hits = hits;
        Conflicts {
            row: &self.row,
            id: &self.id,
            hits: Some(&self.hits[..n]),
        }
    }

    /// True when `stop(row, id)` holds for some candidate that overlaps
    /// entry `e` by more than the threshold: the entries are tested block
    /// by block, and none after the first block where it holds.
    #[inline]
    pub fn any_conflict(
        &self,
        e: usize,
        reach: &Reach,
        radius: &CandidateRadii,
        mut stop: impl FnMut(usize, u64) -> bool,
    ) -> bool {
        let stop = |j: usize| stop(self.row[j] as usize, self.id[j]);
        self.scan_reach(e, reach, radius, Visit(stop))
    }

    /// How many candidates overlap entry `e` by more than the threshold
    /// (those [`Self::conflicts`] lists, counted by the bits of the blocks'
    /// masks).
    #[inline]
    pub fn count_conflicts(&self, e: usize, reach: &Reach, radius: &CandidateRadii) -> usize {
        self.scan_reach(e, reach, radius, Count)
    }

    /// Hands `hits` the entries that overlap entry `e` by more than the
    /// threshold (block masks, entry order).
    #[inline(always)]
    fn scan_reach<H: Hits>(
        &self,
        e: usize,
        reach: &Reach,
        radius: &CandidateRadii,
        hits: H,
    ) -> H::Out {
        match radius {
            CandidateRadii::Uniform(r) => {
                let lim = (2.0 - reach.threshold) * r;
                self.scan_uniform(e, reach.step, lim * lim, hits)
            }
            CandidateRadii::Coded { .. } => {
                let t = reach.threshold;
                let (ri, r) = (self.r[e], &self.r);
                let limit2 = |j: usize, _| {
                    let rj = r[j];
                    let lim = ri + rj - t * ri.min(rj);
                    lim * lim
                };
                self.scan(e, reach.step, limit2, hits)
            }
        }
    }

    /// The scratch of the searches that read the store in place.
    #[inline]
    pub fn row_scan(&mut self) -> &mut RowScan {
        &mut self.row_scan
    }

    /// The level search's scratch: rows and ids of conflicts.
    #[inline]
    pub fn level_scratch(&mut self) -> (&mut Vec<u32>, &mut Vec<u64>) {
        (&mut self.level_rows, &mut self.level_ids)
    }

    /// Hands `hits` the entries `j` within `limit2(j, e)` (squared
    /// distance) of entry `e`: blocks of `BLOCK` entries are tested without
    /// branches into bit masks.
    #[inline(always)]
    fn scan<H: Hits>(
        &self,
        e: usize,
        step: [f64; 3],
        limit2: impl Fn(usize, usize) -> f64,
        hits: H,
    ) -> H::Out {
        let (xi, yi, zi) = (self.x[e], self.y[e], self.z[e]);
        let (x, y, z) = (&self.x, &self.y, &self.z);
        let mask = |base: usize| {
            let xs: &[f64; BLOCK] = x[base..base + BLOCK].try_into().unwrap();
            let ys: &[f64; BLOCK] = y[base..base + BLOCK].try_into().unwrap();
            let zs: &[f64; BLOCK] = z[base..base + BLOCK].try_into().unwrap();
            let mut mask = 0u32;
            for k in 0..BLOCK {
                let dx = (xs[k] - xi) * step[0];
                let dy = (ys[k] - yi) * step[1];
                let dz = (zs[k] - zi) * step[2];
                let d2 = dx * dx + dy * dy + dz * dz;
                mask |= ((d2 < limit2(base + k, e)) as u32) << k;
            }
            mask
        };
        hits.take(self.len, e, mask)
    }

    /// [`Self::scan`] with one limit for every entry, eight entries at a
    /// time in AVX2 or in one AVX-512 vector: the same f64 operations in the same order, so the
    /// same bits (the compiler's own vectors of the portable loop shuffle
    /// scalars; algorithm 2's first count took 12 % less time with these).
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    fn scan_uniform<H: Hits>(&self, e: usize, step: [f64; 3], lim2: f64, hits: H) -> H::Out {
        let (x, y, z) = (&self.x, &self.y, &self.z);
        let centre = [x[e], y[e], z[e]];
        let end = self.len.div_ceil(BLOCK) * BLOCK;
        assert!(x.len() >= end && y.len() >= end && z.len() >= end);
        if self.avx512.0 {
            // SAFETY: the CPU has AVX-512 (`Avx512`), and every block read
            // lies below `end`, within the arrays (asserted).
            return unsafe {
                kernels::scan_avx512([x, y, z], self.len, e, centre, step, lim2, hits)
            };
        }
        // SAFETY: the build enables AVX2, and every block read lies below
        // `end`, within the arrays (asserted).
        let mask = |base: usize| unsafe {
            kernels::within_avx2([x, y, z].map(|a| a.as_ptr().add(base)), centre, step, lim2)
        };
        hits.take(self.len, e, mask)
    }

    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn scan_uniform<H: Hits>(&self, e: usize, step: [f64; 3], lim2: f64, hits: H) -> H::Out {
        self.scan(e, step, |_, _| lim2, hits)
    }
}

/// The gathered kernel's uniform test in AVX2 and AVX-512.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod kernels;

#[cfg(all(test, target_arch = "x86_64", target_feature = "avx2"))]
mod tests;
