//! Pair forces of the overlap energy, row of cells by row of cells.
//!
//! No neighbour lists and no copies: the rows of cells along the fastest
//! axis are contiguous in the store (cells along the row, ids within a
//! cell), so the candidates of a particle are, in each of the up to 9 rows
//! around its own (in order of their global coordinates), the run of the
//! store holding the three cells around its cell ([`gather`]). A
//! branch-free distance test (eight candidates at a time in single
//! precision, from columns of every held particle built once per pass, with
//! a slack; or the exact test alone) keeps those within the (scaled,
//! inflated) contact, and the pair force sums their double-precision
//! terms: in order for one radius, exactly in fixed point for sizes
//! ([`PairLaw::fixed_scale`]). A candidate the slack lets through adds an
//! exact zero. The candidates and their order are the same on every rank
//! and for any thread count, so a force's bits are too, whichever test
//! runs.
//!
//! A particle stays within `skin_cap` of the box of the cell it was binned in
//! (see [`super::Geometry`]), so no pair outside the 27 cells can touch.

use super::fire::InverseMass;
use super::{Geometry, Work};
use crate::particles::{Particles, Radii};
use crate::plan::Plan;
use crate::rng::mix;
use rayon::prelude::*;
use std::ops::Range;

mod gather;
mod levels;
mod lists;
mod pair;
#[cfg(test)]
mod tests;

pub(super) use gather::Single;
use gather::*;
pub(crate) use levels::Wide;
pub use levels::BYTES_PER_SPHERE as WIDE_BYTES_PER_SPHERE;
pub use levels::LIST_BYTES_PER_SPHERE as WIDE_LIST_BYTES_PER_SPHERE;
pub(crate) use lists::Lists;
pub use lists::BYTES_PER_SPHERE as LIST_BYTES_PER_SPHERE;
use pair::*;

/// Salt of the tie-break directions (distinct from the stage salts in `rng`).
const SALT_TIE: u64 = 0x5245_4c41_5854_4945;

/// The minimum-image separation of `CellGrid::delta`, bit for bit, written
/// with selects instead of branches so that loops over it vectorise and do
/// not mispredict.
#[derive(Debug, Clone, Copy)]
pub(super) struct MinImage {
    len: [f64; 3],
    half: [f64; 3],
    periodic: [bool; 3],
    /// `len` on periodic axes, 0 on the others: the fold adds and
    /// subtracts zeros there, as it did when it tested `periodic`.
    wrap: [f64; 3],
}

impl MinImage {
    pub(super) fn new(grid: &crate::grid::CellGrid) -> Self {
        MinImage {
            len: grid.len,
            half: grid.len.map(|l| 0.5 * l),
            periodic: grid.periodic,
            wrap: [0, 1, 2].map(|k| if grid.periodic[k] { grid.len[k] } else { 0.0 }),
        }
    }

    /// `b - a` under the minimum-image convention on periodic axes.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // four arrays indexed by axis
    pub(super) fn delta(&self, a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
        let mut d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        for k in 0..3 {
            d[k] = self.fold(k, d[k]);
        }
        d
    }

    /// The fold's box lengths (0 on walled axes) and half lengths, for
    /// the vector step's own fold (the same operations).
    pub(super) fn wrap_half(&self) -> ([f64; 3], [f64; 3]) {
        (self.wrap, self.half)
    }

    /// A separation `x` along axis `k` folded to the minimum image.
    #[inline(always)]
    pub(super) fn fold(&self, k: usize, x: f64) -> f64 {
        let (l, h) = (self.wrap[k], self.half[k]);
        let down = if x > h { l } else { 0.0 };
        let up = if x < -h { l } else { 0.0 };
        x - down + up
    }
}

/// Overlap figures of the owned particles (local; the caller reduces them).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Overlaps {
    /// Largest overlap of real spheres, relative to the smaller radius.
    pub max_overlap: f64,
    /// Overlapping pairs of real spheres, each counted from both sides (the
    /// global sum is twice the number of pairs).
    pub pair_ends: u64,
    /// Largest `|F|^2 / m` (the scale of the fixed-point force norm).
    pub max_force2: f64,
    /// Largest `m |v|^2`.
    pub max_vel2: f64,
}

impl Overlaps {
    fn merge(self, b: Overlaps) -> Overlaps {
        Overlaps {
            max_overlap: self.max_overlap.max(b.max_overlap),
            pair_ends: self.pair_ends + b.pair_ends,
            max_force2: self.max_force2.max(b.max_force2),
            max_vel2: self.max_vel2.max(b.max_vel2),
        }
    }
}

/// The FIRE terms of one particle: `F . v`, `|F|^2 / m`, `m |v|^2` (from
/// the stored single-precision force and velocity, so that every pass that
/// needs them computes the same bits).
#[inline(always)]
pub(super) fn terms(f: &[f32; 3], v: &[f32; 3], inv_m: f64) -> [f64; 3] {
    let f = f.map(f64::from);
    let v = v.map(f64::from);
    let fv = f[0] * v[0] + f[1] * v[1] + f[2] * v[2];
    let f2 = f[0] * f[0] + f[1] * f[1] + f[2] * f[2];
    let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    [fv, f2 * inv_m, v2 / inv_m]
}

/// A unit direction for the pair (`a`, `b`), `a < b`, from their ids: the
/// push between coincident centres.
fn tie_direction(seed: u64, a: u64, b: u64) -> [f64; 3] {
    let mut h = mix(seed ^ SALT_TIE, a ^ b.rotate_left(29));
    for _ in 0..16 {
        let v = [0, 1, 2].map(|_| {
            h = crate::rng::splitmix64(h);
            2.0 * crate::rng::unit(h) - 1.0
        });
        let n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        if n2 > 1e-4 && n2 <= 1.0 {
            let n = n2.sqrt();
            return v.map(|x| x / n);
        }
    }
    [1.0, 0.0, 0.0]
}

/// The rows of owned cells: runs of `n[d]` consecutive local cells.
pub(super) fn rows(plan: &Plan, particles: &Particles) -> Vec<(Range<usize>, Range<usize>)> {
    let nd = plan.grid.n[plan.grid.order[2]];
    plan.owned_cells()
        .step_by(nd)
        .map(|c| (c..c + nd, particles.cells(c..c + nd)))
        .collect()
}

/// Computes the force on every owned particle into `work.force`, and returns
/// the overlap figures of the real spheres and the FIRE terms' maxima.
pub(super) fn forces(
    plan: &Plan,
    particles: &Particles,
    work: &mut Work,
    geo: &Geometry,
    seed: u64,
) -> crate::Result<Overlaps> {
    if let Some(levels) = work.levels.take() {
        // Its chunks of particles depend on the split: the integrator sums
        // the terms particle by particle.
        work.rows_summed = false;
        let stats = levels::forces_levels(plan, particles, work, geo, seed, &levels);
        work.levels = Some(levels);
        return stats;
    }
    match &particles.radius {
        Radii::Uniform(r) => forces_with::<true>(plan, particles, work, geo, seed, *r),
        Radii::PerParticle(_) => forces_with::<false>(plan, particles, work, geo, seed, 0.0),
    }
}

/// [`forces`]; `MONO` when every radius is `r_mono` (the largest real
/// overlap is then the smallest distance's, so the loop needs no division
/// for it).
fn forces_with<const MONO: bool>(
    plan: &Plan,
    particles: &Particles,
    work: &mut Work,
    geo: &Geometry,
    seed: u64,
    r_mono: f64,
) -> crate::Result<Overlaps> {
    let law = PairLaw::for_pass(plan, geo);
    let avx2 = law.avx2;
    // Reuse the candidate lists when no particle moved too far since they
    // were built; else build them in this pass (or run without them).
    let lists_on = law.slack.is_some() && !work.lists.refused && !work.lists.disabled;
    let reuse =
        lists_on && (work.lists).usable(&law, &work.single, &work.pos, work.owned.clone(), geo);
    if law.slack.is_some() && !reuse {
        work.single
            .build(particles, &work.pos, law.origin, law.scale)?;
    }
    work.lists.reused += reuse as u64;
    let mode = match (reuse, lists_on) {
        (true, _) => Mode::Reuse,
        (false, true) => Mode::Build,
        (false, false) => Mode::Plain,
    };
    let o = work.owned.start;
    let items = rows(plan, particles);
    if mode == Mode::Build {
        let room: usize = items.iter().map(|(_, m)| lists::row_room(m.len())).sum();
        work.lists.prepare(room, work.owned.len())?;
    }
    // The force slice of every item (consecutive, covering the owned range).
    let mut slices = Vec::with_capacity(items.len());
    let mut rest: &mut [[f32; 3]] = &mut work.force;
    for (_, members) in &items {
        let (head, tail) = rest.split_at_mut(members.len());
        slices.push(head);
        rest = tail;
    }
    let radii: &[f64] = match &particles.radius {
        Radii::PerParticle(v) => v,
        Radii::Uniform(_) => &[],
    };
    let row = Row {
        law: &law,
        plan,
        particles,
        exact: Exact {
            pos: &work.pos,
            r: radii,
        },
        single: &work.single,
        vel: &work.vel,
        o,
        seed,
        r_mono,
        inv_mass: InverseMass::new(particles, law.r_min),
    };
    // Each row's stretch of the lists (empty without them).
    let mut stretches: Vec<(&mut [u32], &mut [u16])> = Vec::with_capacity(items.len());
    {
        let with_lists = mode != Mode::Plain;
        let mut entries: &mut [u32] = bytemuck::cast_slice_mut(&mut work.lists.entries[..]);
        let mut counts: &mut [u16] = &mut work.lists.counts;
        for (_, members) in &items {
            let (e, c) = if with_lists {
                (lists::row_room(members.len()), members.len())
            } else {
                (0, 0)
            };
            let (e_head, e_tail) = std::mem::take(&mut entries).split_at_mut(e);
            let (c_head, c_tail) = std::mem::take(&mut counts).split_at_mut(c);
            stretches.push((e_head, c_head));
            entries = e_tail;
            counts = c_tail;
        }
    }
    let row_ok = match mode {
        Mode::Reuse => std::mem::take(&mut work.lists.row_ok),
        _ => vec![true; items.len()],
    };
    let results: Vec<(Overlaps, bool, RowSums)> = items
        .into_par_iter()
        .zip(slices)
        .zip(stretches)
        .zip(row_ok.par_iter())
        .map_init(Vec::new, |hits, ((((cells, members), out), list), &ok)| {
            // A row whose lists did not fit: the exact test this time.
            let mode = if mode == Mode::Reuse && !ok {
                Mode::Exact
            } else {
                mode
            };
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU has AVX2. (Same bits as the portable
                // path: no fused operations, IEEE sqrt and division.)
                return unsafe { row.run_avx2::<MONO>(mode, hits, list, cells, members, out) };
            }
            row.run::<MONO>(mode, hits, list, cells, members, out)
        })
        .collect();
    let stats = results
        .iter()
        .fold(Overlaps::default(), |a, b| a.merge(b.0));
    work.row_sums.clear();
    work.row_sums.extend(results.iter().map(|r| r.2));
    work.rows_summed = true;
    match mode {
        Mode::Build => work
            .lists
            .accept(results.iter().map(|r| !r.1).collect(), law.scale),
        Mode::Reuse => work.lists.row_ok = row_ok,
        _ => {}
    }
    Ok(stats)
}

/// A row of cells' sums of its particles' FIRE terms ([`terms`]), in store
/// order: `F . v`, `|F|^2 / m`, `m |v|^2`. A row is owned by one rank and
/// summed by one thread in the same order on any split, so its sums are
/// the same bits on any number of ranks and threads (the integrator turns
/// them into exact fixed-point sums).
pub(super) type RowSums = [f64; 3];

/// One particle's pair sum: force, largest real overlap (relative),
/// overlapping pair ends, and whether a candidate sits on its centre (see
/// [`PairLaw::sum`]).
type PairSum = ([f64; 3], f64, u64, bool);

/// How a force pass finds the candidates of a particle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// The prefilter (or the exact test), nothing kept.
    Plain,
    /// The prefilter with the lists' skin, kept in the lists.
    Build,
    /// The lists of an earlier pass.
    Reuse,
    /// The exact test on the current centres (a row whose lists did not
    /// fit, in a pass that reuses the others').
    Exact,
}

/// What the force kernel of one row of cells reads.
struct Row<'a> {
    law: &'a PairLaw,
    plan: &'a Plan,
    particles: &'a Particles,
    exact: Exact<'a>,
    single: &'a Single,
    vel: &'a [[f32; 3]],
    o: usize,
    seed: u64,
    r_mono: f64,
    inv_mass: InverseMass<'a>,
}

impl Row<'_> {
    /// [`Row::run`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn run_avx2<const MONO: bool>(
        &self,
        mode: Mode,
        hits: &mut Vec<u32>,
        list: (&mut [u32], &mut [u16]),
        cells: Range<usize>,
        members: Range<usize>,
        out: &mut [[f32; 3]],
    ) -> (Overlaps, bool, RowSums) {
        self.run::<MONO>(mode, hits, list, cells, members, out)
    }

    /// Forces on the particles of the row `cells` (store range `members`)
    /// into `out`. `hits`: scratch; `list`: the row's stretch of the
    /// candidate lists, entries and counts (read, or rebuilt, by the pass's
    /// mode). Also returns whether a build overflowed the stretch, and the
    /// row's sums of the FIRE terms.
    #[inline(always)]
    fn run<const MONO: bool>(
        &self,
        mode: Mode,
        hits: &mut Vec<u32>,
        list: (&mut [u32], &mut [u16]),
        cells: Range<usize>,
        members: Range<usize>,
        out: &mut [[f32; 3]],
    ) -> (Overlaps, bool, RowSums) {
        let (entries, counts) = list;
        let mut overflow = false;
        let (law, plan, particles, pos) = (self.law, self.plan, self.particles, self.exact.pos);
        let mut stats = Overlaps::default();
        let mut sums = [0.0f64; 3];
        let near = Neighbourhood::of_row(plan, cells.start);
        let mut cc = plan.coords_of_local(cells.start);
        let d = plan.grid.order[2];
        let mut at = 0; // the next particle's first entry in `entries`
        for (k, c) in cells.enumerate() {
            cc[d] = k;
            let folded = near_face(&plan.grid, cc);
            let runs = match mode {
                Mode::Reuse => None,
                _ => Some(near.runs(plan, particles, k)),
            };
            let room = runs.map_or(0, |r| {
                r.as_slice().iter().map(|&(lo, hi)| hi - lo).sum::<usize>() + 8
            });
            if mode != Mode::Reuse && hits.len() < room {
                hits.resize(room, 0);
            }
            for i in particles.cell(c) {
                let r0 = if MONO { self.r_mono } else { particles.r(i) }; // requested
                let (ri, inv_m) = (r0 * law.scale, self.inv_mass.of(i));
                let (e, s) = (self.exact, self.single);
                let runs_here = || runs.as_ref().expect("runs").as_slice();
                macro_rules! find {
                    ($fold:literal, $widen:expr, $into:expr) => {
                        law.candidates_through::<MONO, $fold>(
                            e,
                            |q| q,
                            s,
                            $widen,
                            runs.as_ref().expect("runs").as_slice(),
                            i,
                            pos[i],
                            ri,
                            $into,
                        )
                    };
                }
                let found: &[u32] = match mode {
                    Mode::Plain => {
                        let n = if folded {
                            find!(true, 0.0, hits)
                        } else {
                            find!(false, 0.0, hits)
                        };
                        &hits[..n]
                    }
                    Mode::Build if !overflow && at + room <= entries.len() => {
                        let into = &mut entries[at..];
                        let n = if folded {
                            find!(true, lists::SKIN, into)
                        } else {
                            find!(false, lists::SKIN, into)
                        };
                        overflow |= n > u16::MAX as usize;
                        counts[i - members.start] = n.min(u16::MAX as usize) as u16;
                        at += n;
                        &entries[at - n..at]
                    }
                    Mode::Build => {
                        // Beyond the row's stretch: no lists this time.
                        overflow = true;
                        let n = if folded {
                            find!(true, lists::SKIN, hits)
                        } else {
                            find!(false, lists::SKIN, hits)
                        };
                        &hits[..n]
                    }
                    Mode::Exact => {
                        let n = if folded {
                            law.hits_scalar::<MONO, true>(e, runs_here(), i, pos[i], ri, hits)
                        } else {
                            law.hits_scalar::<MONO, false>(e, runs_here(), i, pos[i], ri, hits)
                        };
                        &hits[..n]
                    }
                    Mode::Reuse => {
                        let n = counts[i - members.start] as usize;
                        at += n;
                        &entries[at - n..at]
                    }
                };
                let sum = law.sum_any::<MONO>(folded, e, found, pos[i], ri);
                let t =
                    self.finish::<MONO>(&mut stats, c, i, sum, inv_m, &mut out[i - members.start]);
                for (s, t) in sums.iter_mut().zip(t) {
                    *s += t;
                }
            }
        }
        let (stats, sums) = self.scaled::<MONO>(stats, sums);
        (stats, overflow, sums)
    }

    /// Takes up particle `i`'s (of cell `c`) pair sum `sum`: its force
    /// into `out` (the slow sum when a candidate sits on its centre), its
    /// figures into `stats`; returns its FIRE terms. One radius: the maxima
    /// and terms of `|F|^2` and `|v|^2` unscaled (see [`Row::scaled`]).
    #[inline(always)]
    fn finish<const MONO: bool>(
        &self,
        stats: &mut Overlaps,
        c: usize,
        i: usize,
        sum: PairSum,
        inv_m: f64,
        out: &mut [f32; 3],
    ) -> [f64; 3] {
        let (mut acc, worst, ends, coincident) = sum;
        if coincident {
            acc = (self.law).slow(self.plan, self.particles, self.exact.pos, c, i, self.seed);
        }
        let acc = (self.law).with_weight(acc, self.particles.r(i), &self.exact.pos[i]);
        let f = acc.map(|x| x as f32);
        let t = terms(&f, &self.vel[i - self.o], if MONO { 1.0 } else { inv_m });
        *out = f;
        stats.max_overlap = stats.max_overlap.max(worst);
        stats.pair_ends += ends;
        stats.max_force2 = stats.max_force2.max(t[1]);
        stats.max_vel2 = stats.max_vel2.max(t[2]);
        t
    }

    /// A row's figures from [`Row::finish`]: with one radius the maxima
    /// and the sums scaled by the one mass (rounding is monotonic, so the
    /// maxima are the same bits as the maxima of the scaled terms).
    fn scaled<const MONO: bool>(
        &self,
        mut stats: Overlaps,
        mut sums: RowSums,
    ) -> (Overlaps, RowSums) {
        if let (true, Some(inv_m)) = (MONO, self.inv_mass.uniform()) {
            stats.max_force2 *= inv_m;
            stats.max_vel2 /= inv_m;
            sums[1] *= inv_m;
            sums[2] /= inv_m;
        }
        (stats, sums)
    }
}
