//! The conflicts of one candidate read straight from the store, without a
//! gather (one radius, single grid).
//!
//! A gather converts a whole neighbourhood (about 27 cells' rows) once so
//! that many searches can share it: worth it when most of a cell's rows
//! are searched (algorithm 2's first count), not when one or two are
//! (its rounds, where the gathers took 55 % of the instructions on the
//! README's box of 60). This scan reads the up to nine lines of cells of
//! [`super::neighbourhood`]'s layout in place, eight rows at a time, and
//! tests each row's state only when it is within reach.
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

/// Rows tested together.
const BLOCK: usize = 8;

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
}

impl Default for RowScan {
    fn default() -> Self {
        RowScan {
            near_row: Vec::new(),
            near_slot: Vec::new(),
            bases: [0; 81],
            id: Vec::new(),
            hits: Vec::new(),
        }
    }
}

/// One run of consecutive cells along the fastest axis `d`, as one scan
/// sees it: a row's separation from the centre in lattice units is its
/// offset plus `image` (the first cell's corner less the centre) plus
/// `rise[b]` along `d` past each cell boundary `bounds[b]`.
struct RunFrame {
    image: [i32; 3],
    rise: [i32; 2],
    bounds: [usize; 2],
    /// The slot of the run's first cell's id base; its later cells follow.
    slot: u32,
}

/// What every block of one scan shares.
#[derive(Clone, Copy)]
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
        Conflicts::new(&self.near_row, &self.id, &self.hits[..n])
    }

    /// Writes the rows within reach of row `centre` of cell
    /// `c`, with their cells' id base slots, to the fronts of `near_row`
    /// and `near_slot` (lines, runs, rows in order); returns how many.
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
        // Rows within reach so far, and the id base slots used.
        let mut near = 0;
        let mut slot = 0;
        for_each_line(plan, cc, |first_cell, first_key, [oa, ob]| {
            let mut image = [0i32; 3];
            image[a] = (oa * unit - at_centre[a]) as i32;
            image[b] = (ob * unit - at_centre[b]) as i32;
            for (run, &(image_d, rise)) in runs.iter().zip(&along) {
                let cells = first_cell + run.first..first_cell + run.first + run.len;
                let start = &store.cell_start[cells.start..=cells.end];
                let bound = |k: usize| start[k.min(run.len)] as usize;
                let rows = bound(0)..bound(3);
                if rows.is_empty() {
                    slot += 3;
                    continue;
                }
                image[d] = image_d;
                let frame = RunFrame {
                    image,
                    rise,
                    bounds: [bound(1), bound(2)],
                    slot: slot as u32,
                };
                for k in 0..3 {
                    self.bases[slot + k] = particle_id(first_key + (run.first + k) as u64, 0)
                        .wrapping_sub(bound(k) as u64);
                }
                slot += 3;
                let room = near + rows.len() + BLOCK;
                if self.near_row.len() < room {
                    self.near_row.resize(2 * room, 0);
                    self.near_slot.resize(2 * room, 0);
                }
                near = match d {
                    0 => self.scan_run::<0>(store, rows, &frame, limit, near),
                    1 => self.scan_run::<1>(store, rows, &frame, limit, near),
                    _ => self.scan_run::<2>(store, rows, &frame, limit, near),
                };
            }
        });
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

/// The AVX2 kernels: [`within_portable`] and [`compact_portable`] eight
/// lanes at a time, with the same integer separations and the same f64
/// products and sums in the same order (no fused multiply-add), so the
/// same bits.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod avx2 {
    use super::{Limit, RunFrame, BLOCK};
    use std::arch::x86_64::*;

    /// For each 8-bit mask, its set lanes in order (then zeros).
    const COMPACT: [[u32; BLOCK]; 256] = {
        let mut t = [[0u32; BLOCK]; 256];
        let mut m = 0;
        while m < 256 {
            let (mut k, mut lane) = (0, 0);
            while lane < BLOCK {
                if m & (1 << lane) != 0 {
                    t[m][k] = lane as u32;
                    k += 1;
                }
                lane += 1;
            }
            m += 1;
        }
        t
    };

    /// Lanes at or past each of `past` (all bits set there).
    #[inline(always)]
    unsafe fn past_masks(past: [i32; 2]) -> [__m256i; 2] {
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        // lane >= p  <=>  lane > p - 1 (p is at least -1).
        past.map(|p| _mm256_cmpgt_epi32(lane, _mm256_set1_epi32(p - 1)))
    }

    /// [`super::scan_run_portable`], loading the offsets in place: the
    /// last block of a run of at least a block ends with the run (its lanes
    /// already tested masked off).
    #[inline(always)]
    pub(super) unsafe fn scan_run<const D: usize>(
        o: [&[u16]; 3],
        first: usize,
        frame: &RunFrame,
        limit: Limit,
        out: (&mut [u32], &mut [u32]),
    ) -> usize {
        let len = o[0].len();
        assert!(o[1].len() == len && o[2].len() == len);
        assert!(out.0.len() >= len + BLOCK && out.1.len() >= len + BLOCK);
        let (rows, slots) = (out.0.as_mut_ptr(), out.1.as_mut_ptr());
        let mut found = 0;
        let mut block = |q: usize, keep: u32| {
            let at = first + q;
            let past = super::lanes_past(frame.bounds, at);
            let p = o.map(|o| o.as_ptr().add(q));
            let mask = within::<D>(p, past, frame, limit) & keep;
            found += compact(
                mask,
                at as u32,
                past,
                frame.slot,
                rows.add(found),
                slots.add(found),
            );
        };
        let mut q = 0;
        while q + BLOCK <= len {
            block(q, 0xff);
            q += BLOCK;
        }
        if q < len {
            if len >= BLOCK {
                block(len - BLOCK, (0xff << (q - (len - BLOCK))) & 0xff);
            } else {
                let mut pad = [[0u16; BLOCK]; 3];
                for (pad, o) in pad.iter_mut().zip(o) {
                    pad[..len].copy_from_slice(o);
                }
                let p = [pad[0].as_ptr(), pad[1].as_ptr(), pad[2].as_ptr()];
                let past = super::lanes_past(frame.bounds, first);
                let mask = within::<D>(p, past, frame, limit) & ((1 << len) - 1);
                found += compact(
                    mask,
                    first as u32,
                    past,
                    frame.slot,
                    rows.add(found),
                    slots.add(found),
                );
            }
        }
        found
    }

    /// [`super::within_portable`] of the eight rows at `o`.
    #[inline(always)]
    unsafe fn within<const D: usize>(
        o: [*const u16; 3],
        past: [i32; 2],
        frame: &RunFrame,
        limit: Limit,
    ) -> u32 {
        let [m0, m1] = past_masks(past);
        let rise = _mm256_add_epi32(
            _mm256_and_si256(m0, _mm256_set1_epi32(frame.rise[0])),
            _mm256_and_si256(m1, _mm256_set1_epi32(frame.rise[1])),
        );
        let d: [(__m256d, __m256d); 3] = std::array::from_fn(|axis| {
            let o = _mm256_cvtepu16_epi32(_mm_loadu_si128(o[axis] as *const __m128i));
            let mut q = _mm256_add_epi32(o, _mm256_set1_epi32(frame.image[axis]));
            if axis == D {
                q = _mm256_add_epi32(q, rise);
            }
            let s = _mm256_set1_pd(limit.step[axis]);
            (
                _mm256_mul_pd(_mm256_cvtepi32_pd(_mm256_castsi256_si128(q)), s),
                _mm256_mul_pd(_mm256_cvtepi32_pd(_mm256_extracti128_si256::<1>(q)), s),
            )
        });
        let lim2 = _mm256_set1_pd(limit.lim2);
        let half = |x: __m256d, y: __m256d, z: __m256d| {
            let d2 = _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(x, x), _mm256_mul_pd(y, y)),
                _mm256_mul_pd(z, z),
            );
            _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d2, lim2)) as u32
        };
        half(d[0].0, d[1].0, d[2].0) | half(d[0].1, d[1].1, d[2].1) << 4
    }

    /// [`super::compact_portable`] into the eight entries at `rows` and
    /// `slots`.
    #[inline(always)]
    unsafe fn compact(
        mask: u32,
        at: u32,
        past: [i32; 2],
        slot: u32,
        rows: *mut u32,
        slots: *mut u32,
    ) -> usize {
        let order = _mm256_loadu_si256(COMPACT[mask as usize & 0xff].as_ptr() as *const __m256i);
        let [m0, m1] = past_masks(past);
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let row = _mm256_add_epi32(_mm256_set1_epi32(at as i32), lane);
        let slot = _mm256_sub_epi32(_mm256_sub_epi32(_mm256_set1_epi32(slot as i32), m0), m1);
        _mm256_storeu_si256(
            rows as *mut __m256i,
            _mm256_permutevar8x32_epi32(row, order),
        );
        _mm256_storeu_si256(
            slots as *mut __m256i,
            _mm256_permutevar8x32_epi32(slot, order),
        );
        mask.count_ones() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::super::neighbourhood::Neighbourhood;
    use super::*;
    use crate::candidates::CandidateRadii;
    use crate::grid::CellGrid;

    /// Every row's conflicts from the store in place are the gathered
    /// kernel's, in the same order: walls and periodic axes (two cells
    /// across included), ranks with halo cells, runs shorter and longer
    /// than a block, rows left out, overlaps tolerated.
    #[test]
    fn row_scans_find_the_gathered_conflicts() {
        let mut next = crate::rng::test_stream(0x9e37_79b9_7f4a_7c15u64);
        let mut uniform = move || crate::rng::unit(next());
        // Box, periodic axes, rank, ranks, spheres drawn.
        type Scene = ([f64; 3], [bool; 3], usize, usize, usize);
        let scenes: [Scene; 5] = [
            ([12.0, 10.0, 9.0], [false; 3], 0, 1, 600),
            ([12.0, 10.0, 9.0], [true; 3], 0, 1, 600),
            ([4.0, 14.0, 8.5], [true, false, true], 0, 1, 900),
            ([14.0, 8.0, 8.0], [true, true, false], 1, 3, 700),
            ([10.0, 6.0, 6.0], [false; 3], 0, 1, 100),
        ];
        for (len, periodic, rank, ranks, count) in scenes {
            let grid = CellGrid::new([0.0; 3], len, periodic, 2.0);
            let plan = Plan::new(grid, rank, ranks).unwrap();
            let g = &plan.grid;
            let spheres: Vec<([f64; 3], f64)> = (0..count)
                .map(|_| ([0, 1, 2].map(|a| uniform() * len[a]), 1.0))
                .filter(|s| plan.local_of_coords(g.coords_of(&s.0)).is_some())
                .collect();
            let (mut store, _) = Candidates::from_spheres(&plan, &spheres);
            store.radius = CandidateRadii::Uniform(1.0);
            let left_out: Vec<bool> = (0..store.len()).map(|_| uniform() < 0.3).collect();
            let include = |i: usize| !left_out[i];
            for threshold in [0.0, 0.1] {
                let reach = Reach {
                    step: g.h.map(|h| h / UNIT),
                    threshold,
                };
                let (mut nb, mut scan) = (Neighbourhood::default(), RowScan::default());
                let mut pairs = 0;
                for c in 0..plan.local_cells() {
                    nb.gather(&plan, &store, c, include);
                    for e in nb.centre() {
                        let (i, _) = nb.entry(e);
                        let gathered: Vec<(usize, u64)> =
                            nb.conflicts(e, &reach, &store.radius).iter().collect();
                        let scanned: Vec<(usize, u64)> = scan
                            .conflicts(&plan, &store, c, i, include, &reach, 1.0)
                            .iter()
                            .collect();
                        assert_eq!(scanned, gathered, "cell {c} row {i}");
                        pairs += gathered.len();
                    }
                }
                assert!(pairs > 0);
            }
        }
    }

    /// The AVX2 run scan writes what the portable one does, on runs
    /// shorter and longer than a block, straddling cell boundaries, with
    /// separations at the limit itself.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[test]
    fn avx2_run_scans_equal_the_portable_ones() {
        let mut next = crate::rng::test_stream(0x2545_f491_4f6c_dd1du64);
        for len in 1..40 {
            for _ in 0..200 {
                let o: [Vec<u16>; 3] =
                    std::array::from_fn(|_| (0..len).map(|_| next() as u16).collect());
                let first = (next() % 1000) as usize;
                let mut bounds = [
                    first + (next() % 45) as usize,
                    first + (next() % 45) as usize,
                ];
                bounds.sort();
                let frame = RunFrame {
                    image: std::array::from_fn(|_| (next() % 196_608) as i32 - 131_072),
                    rise: [65_536, [65_536, -131_072][next() as usize % 2]],
                    bounds,
                    slot: (next() % 70) as u32,
                };
                let step = [1.0 / 65_536.0, 0.75 / 65_536.0, 1.25 / 65_536.0];
                // A limit met exactly by the first row now and then.
                let lim2 = if next() % 4 == 0 {
                    let q = [0, 1, 2].map(|axis| o[axis][0] as i32 + frame.image[axis]);
                    separation2(q, step)
                } else {
                    (next() % 4096) as f64 / 1024.0
                };
                let limit = Limit { step, lim2 };
                let o = [&o[0][..], &o[1][..], &o[2][..]];
                let mut a = (vec![0u32; len + BLOCK], vec![0u32; len + BLOCK]);
                let mut b = a.clone();
                let n = scan_run_portable::<1>(o, first, &frame, limit, (&mut a.0, &mut a.1));
                // SAFETY: the build enables AVX2.
                let m =
                    unsafe { avx2::scan_run::<1>(o, first, &frame, limit, (&mut b.0, &mut b.1)) };
                assert_eq!(n, m);
                assert_eq!(a.0[..n], b.0[..n]);
                assert_eq!(a.1[..n], b.1[..n]);
            }
        }
    }
}
