//! The conflicts of one candidate read straight from the store, without a
//! gather (one radius, single grid).
//!
//! A gather converts a whole neighbourhood (about 27 cells' rows) once so
//! that many searches can share it: worth it when most of a cell's rows
//! are searched (algorithm 2's first count), not when one or two are
//! (its rounds, where the gathers took 55 % of the instructions on the
//! README's box of 60). This scan reads the up to nine lines of cells of
//! [`super::neighbourhood`]'s layout in place (first where each line's
//! rows lie, then the rows: eight at a time in AVX2, sixteen in AVX-512
//! where the CPU has it), skips a line out of reach across the other two
//! axes, and tests each row's state only when it is within reach.
//!
//! The test is the gather's, operation for operation: the separation along
//! an axis is the exact integer `(image + offset) - centre` in lattice
//! units, times the lattice step; the squared distance is summed x, y, z
//! and compared with the same limit. So a pair conflicts here exactly when
//! it does in the gathered kernel, and the conflicts come in the same
//! order (lines, runs, rows).

use super::neighbourhood::{for_each_line, Conflicts, Reach, Runs, UNIT};
use crate::candidates::Candidates;
use crate::insert::particle_id;
use crate::plan::Plan;
use std::sync::atomic::AtomicU8;

/// Rows tested together.
const BLOCK: usize = 8;

/// The scans sixteen rows at a time, where the CPU has AVX-512.
#[cfg(target_arch = "x86_64")]
mod avx512;

/// True when this CPU runs the AVX-512 kernels.
pub(super) fn avx512_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    return avx512::available();
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Room the kernels may write past a scan's rows.
#[cfg(target_arch = "x86_64")]
const SPARE: usize = avx512::LANES;
#[cfg(not(target_arch = "x86_64"))]
const SPARE: usize = BLOCK;

/// The scratch of one thread's row scans.
#[derive(Debug)]
pub struct RowScan {
    /// Rows within reach, and the slot of their cell's id base.
    near_row: Vec<u32>,
    near_slot: Vec<u32>,
    /// Id bases (`particle_id(key, 0) - first row`) of the cells scanned:
    /// three per run, at most three runs on each of nine lines.
    bases: [u64; 81],
    /// The ids of the rows within reach, and which of those are kept.
    id: Vec<u64>,
    hits: Vec<u32>,
    /// The conflicts the last search found (the front of `hits`).
    found: usize,
    /// The runs of one search: three on each of nine lines at most.
    segments: [Segment; 27],
    /// The CPU runs the AVX-512 scan.
    avx512: bool,
}

impl Default for RowScan {
    fn default() -> Self {
        RowScan {
            near_row: Vec::new(),
            near_slot: Vec::new(),
            bases: [0; 81],
            id: Vec::new(),
            hits: Vec::new(),
            found: 0,
            segments: std::array::from_fn(|_| Segment::default()),
            avx512: avx512_available(),
        }
    }
}

/// One run of consecutive cells along the fastest axis `d`, as one scan
/// sees it: a row's separation from the centre in lattice units is its
/// offset plus `image` (the first cell's corner less the centre) plus
/// `rise[b]` along `d` past each cell boundary `bounds[b]`.
#[derive(Debug, Clone, Copy, Default)]
struct RunFrame {
    image: [i32; 3],
    rise: [i32; 2],
    bounds: [usize; 2],
    /// The slot of the run's first cell's id base; its later cells follow.
    slot: u32,
}

/// One run of one line, found by [`RowScan::near`]'s first pass.
#[derive(Debug, Clone, Default)]
struct Segment {
    rows: std::ops::Range<u32>,
    frame: RunFrame,
}

/// True when no row of a line's cells can be within the limit: the least
/// separations across the line's two other axes alone (`images`, the
/// cells' corner less the centre along each, offsets `0..UNIT`, lattice
/// steps `steps`) already reach it. Exact: a row's squared distance sums,
/// in rounded steps that never decrease, terms at least these two.
#[inline(always)]
fn out_of_reach(images: [i32; 2], steps: [f64; 2], limit: Limit) -> bool {
    let least = [0, 1].map(|k| {
        let lo = images[k] as i64;
        let hi = lo + UNIT as i64 - 1;
        let q = if lo > 0 {
            lo
        } else if hi < 0 {
            -hi
        } else {
            0
        };
        let t = q as f64 * steps[k];
        t * t
    });
    least[0] + least[1] >= limit.lim2
}

/// Asks for what a search from local cell `c` reads first, for a search
/// to come: at `stage` 0, the `cell_start` entries of its lines; at 1, the
/// first and last offsets and `states` of each line's rows (reading the
/// entries stage 0 asked for), and tells `rows_ahead` of those two rows.
/// Only a hint: a line it misses is read anyway.
pub fn prefetch_search(
    plan: &Plan,
    store: &Candidates,
    states: &[AtomicU8],
    c: usize,
    stage: u8,
    rows_ahead: impl Fn(usize),
) {
    let d = plan.grid.order[2];
    let cc = plan.coords_of_local(c);
    let before = cc[d].saturating_sub(1);
    let last = store.cell_start.len() - 1;
    for_each_line(plan, cc, |first_cell, _, _| {
        let f = (first_cell + before).min(last);
        if stage == 0 {
            prefetch_line(&store.cell_start[f]);
        } else {
            let start = store.cell_start[f] as usize;
            let end = store.cell_start[(f + 3).min(last)] as usize;
            if start < end {
                prefetch(store, start);
                prefetch(store, end - 1);
                prefetch_line(&states[start]);
                prefetch_line(&states[end - 1]);
                rows_ahead(start);
                rows_ahead(end - 1);
            }
        }
    });
}

/// Asks for the cache line holding `x`.
#[inline(always)]
pub(super) fn prefetch_line<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
            x as *const T as *const i8,
        )
    };
}

/// Asks for the cache lines of row `i`'s offsets.
#[inline(always)]
fn prefetch(store: &Candidates, i: usize) {
    for axis in &store.offset {
        prefetch_line(&axis[i]);
    }
}

/// What every block of one scan shares.
#[derive(Debug, Clone, Copy)]
struct Limit {
    step: [f64; 3],
    lim2: f64,
}

impl RowScan {
    /// The candidates within `reach` of row `centre` of local cell `c` (all
    /// of radius `r`) for which `include(row)` holds.
    #[allow(clippy::too_many_arguments)]
    pub fn conflicts(
        &mut self,
        plan: &Plan,
        store: &Candidates,
        c: usize,
        centre: usize,
        include: impl Fn(usize) -> bool,
        reach: &Reach,
        r: f64,
    ) -> Conflicts<'_> {
        let near = self.near(plan, store, c, centre, reach, r);
        self.keep(near, centre, include)
    }

    /// The first `near` rows within reach with their ids, but `centre` and
    /// those `include` leaves out: written always, kept by advancing, so no
    /// branch on a state (as likely deleted as not).
    fn keep(
        &mut self,
        near: usize,
        centre: usize,
        include: impl Fn(usize) -> bool,
    ) -> Conflicts<'_> {
        if self.id.len() < near {
            self.id.resize(near, 0);
            self.hits.resize(near, 0);
        }
        let mut n = 0;
        let rows = self.near_row[..near].iter().zip(&self.near_slot[..near]);
        for (h, (&i, &t)) in rows.enumerate() {
            self.id[h] = self.bases[t as usize].wrapping_add(i as u64);
            self.hits[n] = h as u32;
            let i = i as usize;
            n += (i != centre && include(i)) as usize;
        }
        self.found = n;
        self.found()
    }

    /// The conflicts of the last search, again.
    pub fn found(&self) -> Conflicts<'_> {
        Conflicts::new(&self.near_row, &self.id, &self.hits[..self.found])
    }

    /// Writes the rows within reach of row `centre` of cell
    /// `c`, with their cells' id base slots, to the fronts of `near_row`
    /// and `near_slot` (lines, runs, rows in order); returns how many.
    ///
    /// Two passes: the first finds every run's rows and frame (its loads of
    /// `cell_start` close together, so they overlap) and asks for the
    /// first lines of its offsets; the second scans them. A line whose
    /// cells are out of reach across the other two axes alone is skipped.
    #[allow(clippy::too_many_arguments)]
    fn near(
        &mut self,
        plan: &Plan,
        store: &Candidates,
        c: usize,
        centre: usize,
        reach: &Reach,
        r: f64,
    ) -> usize {
        let g = &plan.grid;
        let [a, b, d] = g.order;
        let cc = plan.coords_of_local(c);
        let runs = Runs::along(plan, d, cc[d]);
        let lim = (2.0 - reach.threshold) * r;
        let limit = Limit {
            step: reach.step,
            lim2: lim * lim,
        };
        let at_centre = [0, 1, 2].map(|axis| store.offset[axis][centre] as i64);
        let unit = UNIT as i64;
        // Each run's cells' images along `d` less the centre, the same on
        // every line: the first one's and the rises past its boundaries.
        let mut along = [(0i32, [0i32; 2]); 3];
        for (along, run) in along.iter_mut().zip(runs.iter()) {
            let image = run.offset.map(|o| (o * unit - at_centre[d]) as i32);
            *along = (image[0], [image[1] - image[0], image[2] - image[1]]);
        }
        let mut segments = 0;
        let mut slot = 0;
        let mut rows_held = 0;
        let steps_ab = [limit.step[a], limit.step[b]];
        for_each_line(plan, cc, |first_cell, first_key, [oa, ob]| {
            // Built whole, not by an index per axis: stores to single
            // lanes and a load of the whole array after them defeat the
            // store forwarding (a fifth of this function's samples in perf).
            let (image_a, image_b) = (
                (oa * unit - at_centre[a]) as i32,
                (ob * unit - at_centre[b]) as i32,
            );
            let first_slot = slot;
            slot += 3 * runs.iter().count();
            if out_of_reach([image_a, image_b], steps_ab, limit) {
                return;
            }
            for ((run, &(image_d, rise)), k) in runs.iter().zip(&along).zip(0..) {
                let cells = first_cell + run.first..first_cell + run.first + run.len;
                let start = &store.cell_start[cells.start..=cells.end];
                let bound = |k: usize| start[k.min(run.len)] as usize;
                let rows = bound(0)..bound(3);
                if rows.is_empty() {
                    continue;
                }
                let run_slot = first_slot + 3 * k;
                for k in 0..3 {
                    self.bases[run_slot + k] = particle_id(first_key + (run.first + k) as u64, 0)
                        .wrapping_sub(bound(k) as u64);
                }
                prefetch(store, rows.start);
                let image: [i32; 3] = std::array::from_fn(|axis| {
                    if axis == a {
                        image_a
                    } else if axis == b {
                        image_b
                    } else {
                        image_d
                    }
                });
                rows_held += rows.len();
                self.segments[segments] = Segment {
                    rows: rows.start as u32..rows.end as u32,
                    frame: RunFrame {
                        image,
                        rise,
                        bounds: [bound(1), bound(2)],
                        slot: run_slot as u32,
                    },
                };
                segments += 1;
            }
        });
        let room = rows_held + SPARE;
        if self.near_row.len() < room {
            self.near_row.resize(2 * room, 0);
            self.near_slot.resize(2 * room, 0);
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx512 {
            let o = [&store.offset[0][..], &store.offset[1], &store.offset[2]];
            let (segments, rows, slots) = (
                &self.segments[..segments],
                &mut self.near_row[..],
                &mut self.near_slot[..],
            );
            // SAFETY: `avx512` says the CPU has what the kernel needs.
            return unsafe {
                match d {
                    0 => avx512::scan_segments::<0>(o, segments, limit, rows, slots),
                    1 => avx512::scan_segments::<1>(o, segments, limit, rows, slots),
                    _ => avx512::scan_segments::<2>(o, segments, limit, rows, slots),
                }
            };
        }
        let mut near = 0;
        for k in 0..segments {
            let Segment { rows, frame } = &self.segments[k];
            let (rows, frame) = (rows.start as usize..rows.end as usize, *frame);
            near = match d {
                0 => self.scan_run::<0>(store, rows, &frame, limit, near),
                1 => self.scan_run::<1>(store, rows, &frame, limit, near),
                _ => self.scan_run::<2>(store, rows, &frame, limit, near),
            };
        }
        near
    }

    /// Appends the rows of `rows` (one run, `D` its axis) within the limit
    /// at `near` (room for the run and a block) and returns the new end.
    #[inline(always)]
    fn scan_run<const D: usize>(
        &mut self,
        store: &Candidates,
        rows: std::ops::Range<usize>,
        frame: &RunFrame,
        limit: Limit,
        near: usize,
    ) -> usize {
        let o = [0, 1, 2].map(|axis| &store.offset[axis][rows.clone()]);
        let out = (&mut self.near_row[near..], &mut self.near_slot[near..]);
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        // SAFETY: the build enables AVX2.
        let found = unsafe { avx2::scan_run::<D>(o, rows.start, frame, limit, out) };
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
        let found = scan_run_portable::<D>(o, rows.start, frame, limit, out);
        near + found
    }
}

/// [`RowScan::scan_run`] over the offsets `o` of rows `first..`, block by
/// block: writes each row within the limit and its slot to the fronts of
/// `out` (room for the rows and a block) and returns how many.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
fn scan_run_portable<const D: usize>(
    o: [&[u16]; 3],
    first: usize,
    frame: &RunFrame,
    limit: Limit,
    out: (&mut [u32], &mut [u32]),
) -> usize {
    let len = o[0].len();
    let mut found = 0;
    let mut q = 0;
    while q < len {
        let take = (len - q).min(BLOCK);
        let mut pad = [[0u16; BLOCK]; 3];
        for (pad, o) in pad.iter_mut().zip(o) {
            pad[..take].copy_from_slice(&o[q..q + take]);
        }
        let at = first + q;
        let past = lanes_past(frame.bounds, at);
        let mask = within_portable::<D>([&pad[0], &pad[1], &pad[2]], past, frame, limit)
            & ((1 << take) - 1);
        found += compact_portable(
            mask,
            at as u32,
            past,
            frame.slot,
            &mut out.0[found..],
            &mut out.1[found..],
        );
        q += take;
    }
    found
}

/// The first lane of the block at row `at` at or past each boundary
/// (-1: all of them; `BLOCK`: none).
#[inline(always)]
fn lanes_past(bounds: [usize; 2], at: usize) -> [i32; 2] {
    bounds.map(|b| (b as i64 - at as i64).clamp(-1, BLOCK as i64) as i32)
}

/// Writes row `at + k` and slot `slot + (k >= past[0]) + (k >= past[1])`
/// for each set bit k of `mask`, in order, to the fronts of `rows` and
/// `slots`; returns how many.
#[inline(always)]
fn compact_portable(
    mut mask: u32,
    at: u32,
    past: [i32; 2],
    slot: u32,
    rows: &mut [u32],
    slots: &mut [u32],
) -> usize {
    let mut n = 0;
    while mask != 0 {
        let k = mask.trailing_zeros();
        mask &= mask - 1;
        rows[n] = at + k;
        slots[n] = slot + (k as i32 >= past[0]) as u32 + (k as i32 >= past[1]) as u32;
        n += 1;
    }
    n
}

/// A bit per row of a block (bit k: row k) within the limit: row k's
/// offsets are `o[axis][k]`, its separation the frame's (`past`: the first
/// lane past each boundary).
#[inline(always)]
fn within_portable<const D: usize>(
    o: [&[u16; BLOCK]; 3],
    past: [i32; 2],
    frame: &RunFrame,
    limit: Limit,
) -> u32 {
    let mut mask = 0u32;
    // Lane k of three arrays at once.
    #[allow(clippy::needless_range_loop)]
    for k in 0..BLOCK {
        let lane = k as i32;
        let rise =
            (lane >= past[0]) as i32 * frame.rise[0] + (lane >= past[1]) as i32 * frame.rise[1];
        let q: [i32; 3] = std::array::from_fn(|axis| {
            o[axis][k] as i32 + frame.image[axis] + if axis == D { rise } else { 0 }
        });
        mask |= ((separation2(q, limit.step) < limit.lim2) as u32) << k;
    }
    mask
}

/// The squared distance of a separation `q` in lattice units of `step`:
/// the gather's operations (`step` times an exact integer per axis, the
/// squares summed x, y, z), so the same bits.
#[inline(always)]
fn separation2(q: [i32; 3], step: [f64; 3]) -> f64 {
    let dx = q[0] as f64 * step[0];
    let dy = q[1] as f64 * step[1];
    let dz = q[2] as f64 * step[2];
    dx * dx + dy * dy + dz * dz
}

/// The scans of the build's baseline, eight rows at a time.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod avx2;

#[cfg(test)]
mod tests;
