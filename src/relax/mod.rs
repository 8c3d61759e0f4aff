//! Relaxation: spheres placed at the count a target packing fraction needs
//! (with overlaps) are pushed apart until the largest overlap is below a
//! tolerance. The stored radii never change: for high targets
//! the pair law sees them scaled by a factor falling to 1 (the schedule).
//!
//! The overlap energy `E = 1/2 sum (R_i + R_j - d_ij)^2` over overlapping
//! pairs is minimised by FIRE 2.0 (Bitzek et al. 2006; Guénolé et al. 2020):
//! damped dynamics whose velocity is mixed towards the force while the power
//! `P = F . v` stays positive, and stopped (with a half step back and a
//! smaller time step) when it turns negative. `R = r (1 + inflate)`: the
//! energy sees slightly inflated spheres, so the real ones separate with a
//! margin well before the energy itself reaches zero.
//!
//! The pieces:
//! * [`forces`]: the cell-major force kernel (no neighbour lists: each row of
//!   cells gathers its neighbourhood once into contiguous columns, a
//!   vectorised distance test picks the candidates of every particle, the
//!   pair force sums them), and the overlap statistics;
//! * [`fire`]: the integrator and its exact (fixed-point) global sums;
//! * [`descent`]: one descent at a fixed growth factor (the iteration loop,
//!   the stall rule);
//! * [`growth`]: the growth schedule to random close packing (radii seen
//!   as `s r`, `s` falling from above 1 to 1 in steps);
//! * [`checkpoint`]: the state written after an iteration every so many
//!   seconds, and read back to resume a killed run on any number of ranks;
//! * [`migrate`]: re-binning into cells sorted by (cell, id), migration of
//!   particles to the neighbour rank owning their new plane, halo rebuild.
//!
//! Memory: the store (centre f64, id, radius when they vary) and single-
//! precision velocities and forces; masses, the FIRE terms and the drift
//! are derived when needed. [`bytes_per_sphere`] is the peak, which the run
//! checks before it starts.
//!
//! Determinism: a particle's force sums its candidates in an order fixed by
//! global cell coordinates and ids (the gathered columns are the same on
//! every rank); the integrator is per particle except for the FIRE power and
//! norms, which are fixed-point integer sums, and the decisions to re-bin or
//! stop, which are maxima. So the result is the same bits for any number of
//! ranks or threads.
//!
//! Between re-bins a particle may stray at most `skin_cap` outside the box of
//! the cell it was binned in; the cell edge leaves room for that (the grid of
//! a relaxing run is built with a cell edge of
//! `max_diameter * (1 + RELAX_SKIN)`).

pub mod checkpoint;
mod descent;
mod fire;
mod forces;
pub mod growth;
mod migrate;
mod settle;
#[cfg(test)]
mod tests;

use crate::comm::Comm;
use crate::particles::Particles;
use crate::plan::Plan;
use crate::trace::StageClock;
use std::ops::Range;

/// Relative extra cell edge a relaxing run's grid needs: build it with
/// `CellGrid::new(lo, len, periodic, max_diameter * (1.0 + RELAX_SKIN))`.
/// The margin `RELAX_SKIN * max_diameter` is what particles may stray from
/// their cells between re-binnings. (A grid without it still works, but re-bins at every
/// iteration.)
pub const RELAX_SKIN: f64 = 0.2;

/// Default `--overlap-tolerance`: relative to the smaller radius of a pair.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;

/// Default `--max-iterations`.
pub const DEFAULT_MAX_ITERATIONS: u64 = 200_000;

/// Iterations between trace rows.
pub(crate) const ROW_EVERY: u64 = 100;
/// Iterations between progress lines.
pub(crate) const PROGRESS_EVERY: u64 = 1000;

/// What relaxation is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelaxParams {
    /// Largest overlap accepted, relative to the smaller radius of a pair.
    pub tolerance: f64,
    /// Iterations after which relaxation gives up.
    pub max_iterations: u64,
    /// Seed of the tie-break directions of coincident centres.
    pub seed: u64,
    /// Growth steps (0: no growth, the spheres are pushed apart at their
    /// final radii; [`growth::auto_steps`] picks them from a target).
    pub growth_steps: u64,
    /// Settle under gravity along this axis first ([`settle`]).
    pub gravity: Option<usize>,
    /// Keep candidate lists between force passes. Off when memory is
    /// short ([`bytes_per_sphere`] without them): every pass then finds
    /// the candidates again, the same bits, more slowly.
    pub lists: bool,
}

impl Default for RelaxParams {
    fn default() -> Self {
        RelaxParams {
            tolerance: DEFAULT_TOLERANCE,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            seed: 1,
            growth_steps: 0,
            gravity: None,
            lists: true,
        }
    }
}

/// What relaxation reached (global: the same on every rank).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelaxOutcome {
    /// Iterations run.
    pub iterations: u64,
    /// Largest overlap left, relative to the smaller radius of the pair.
    pub max_overlap: f64,
    /// True when `max_overlap < tolerance`.
    pub converged: bool,
    /// True when relaxation stopped early, before `max_iterations`, because
    /// neither the largest overlap nor the number of overlapping pairs had
    /// fallen for many iterations (a jammed packing: lower the target).
    pub stalled: bool,
    /// Growth steps run (0: none).
    pub growth_steps: u64,
    /// The largest growth factor at which the final centres hold the
    /// spheres without any overlap (1 when converged; less when jammed
    /// or stopped early): [`growth::overlap_free_scale`].
    pub overlap_free_scale: f64,
    /// The packing fraction of that overlap-free packing (the fraction
    /// the spheres jammed at, when they did).
    pub overlap_free_fraction: f64,
}

impl RelaxOutcome {
    /// Why relaxation did not converge, for an error or a warning (the
    /// fraction it jammed at, what to change).
    pub fn failure(&self, tolerance: f64) -> String {
        let why = if self.stalled {
            "the spheres jammed"
        } else {
            "relaxation ran out of iterations"
        };
        let rate = if self.growth_steps > 0 {
            format!(" (with {} growth steps)", self.growth_steps)
        } else {
            String::new()
        };
        format!(
            "{why} at a packing fraction of {:.4}{rate}: after {} iterations the largest overlap is {:.3e} of the smaller radius, above the tolerance {tolerance:e}; the same centres hold the spheres scaled by {:.6} without overlap (lower the target, raise --growth-steps or --max-iterations, or pass --best-effort to write that {:.4} packing)",
            self.overlap_free_fraction,
            self.iterations,
            self.max_overlap,
            self.overlap_free_scale,
            self.overlap_free_fraction,
        )
    }
}

/// Scales every radius of `particles` (owned and ghost) by `scale`: the
/// overlap-free packing a relaxation that did not converge leaves
/// ([`RelaxOutcome::overlap_free_scale`]), for `--best-effort`.
pub fn shrink(particles: &mut Particles, scale: f64) {
    match &mut particles.radius {
        crate::particles::Radii::Uniform(r) => *r *= scale,
        crate::particles::Radii::PerParticle(v) => v.iter_mut().for_each(|r| *r *= scale),
    }
}

/// The lengths relaxation works with (global, the same on every rank).
#[derive(Debug, Clone, Copy)]
struct Geometry {
    /// The energy sees radii `r * inflate`.
    inflate: f64,
    /// How far a particle may stray outside the box of the cell it was
    /// binned in before it must be re-binned: half the room the cells leave
    /// beyond the largest contact distance (half of it per partner).
    skin_cap: f64,
    /// The axes along which a cell's neighbours are not all the cells (the
    /// others need no drift limit).
    limited: [bool; 3],
    /// Smallest radius (masses are relative to it).
    r_min: f64,
    /// Largest radius (a settling bed's weights are relative to it).
    r_max: f64,
    /// Largest step of a particle in one iteration is `step * r`.
    step: f64,
    /// Growth factor: the pair law and the walls see radii `scale * r`.
    scale: f64,
    /// Seed of the growth schedule's shake ([`fire::Shake`]).
    seed: u64,
    /// Gravity while a bed settles: the axis, and the weight of a sphere
    /// of the smallest radius (weights grow as `r^3`), pulling towards the
    /// axis' lower wall.
    gravity: Option<(usize, f64)>,
}

/// Inflation of the radii the energy sees, relative (the real spheres end
/// separated by about this fraction of a radius).
const INFLATE: f64 = 1e-3;
/// Largest step per iteration, relative to the particle's radius.
const STEP: f64 = 0.1;

impl Geometry {
    /// The lengths for radii between `r_min` and `r_max` that the pair law
    /// sees scaled by at most `s_max`, for a relaxation of seed `seed`.
    fn new(plan: &Plan, r_min: f64, r_max: f64, s_max: f64, seed: u64) -> Self {
        let g = &plan.grid;
        // Along an axis of at most two cells (three, periodic) every cell
        // neighbours every other, so no drift can hide a pair there.
        let limited = [0, 1, 2].map(|a| g.n[a] > 3 || (g.n[a] == 3 && !g.periodic[a]));
        let h = (0..3)
            .filter(|&a| limited[a])
            .map(|a| g.h[a])
            .fold(f64::INFINITY, f64::min);
        // Room in a cell beyond the largest (inflated) contact distance: the
        // drift of both partners of a pair must fit in it.
        let d_max = 2.0 * r_max;
        let room = (h - d_max).max(0.0);
        let inflate = INFLATE.min(0.25 * room / d_max);
        let room = (h - d_max * s_max * (1.0 + inflate)).max(0.0);
        Geometry {
            inflate: 1.0 + inflate,
            skin_cap: 0.5 * room,
            limited,
            r_min,
            r_max,
            step: STEP,
            scale: 1.0,
            seed,
            gravity: None,
        }
    }
}

/// A drift relative to the drift `allowed` (`> 1`: a pair may be missed:
/// re-bin; `0`: no drift at all).
#[inline]
fn drift_ratio(drift: f64, allowed: f64) -> f64 {
    if drift == 0.0 {
        0.0
    } else if allowed > 0.0 {
        drift / allowed
    } else {
        f64::INFINITY
    }
}

/// The working state: positions of every held particle (taken out of the
/// store while relaxing), and the integrator state of the owned ones (single
/// precision: velocities and forces steer the steps, positions stay exact).
/// Everything else (masses, the FIRE terms, the drift) is derived.
#[derive(Clone)]
struct Work {
    /// Centres of every held particle (owned and ghost), in store order.
    pos: Vec<[f64; 3]>,
    /// The owned particles' range in the store.
    owned: Range<usize>,
    /// Velocities of the owned particles.
    vel: Vec<[f32; 3]>,
    /// Forces on the owned particles.
    force: Vec<[f32; 3]>,
    /// Single-precision centres of every held particle (the force
    /// kernel's prefilter; rebuilt in place by every force pass).
    single: forces::Single,
    /// The kernel's candidate lists (owned particles; ended at a re-bin,
    /// which uses their buffer as its scratch).
    lists: forces::Lists,
    /// The levels of cells of a wide size distribution (`None`: the
    /// single grid), the same on every rank.
    levels: Option<crate::levels::Levels>,
    /// The copies and index a pass with levels works on.
    wide: forces::Wide,
    /// The last force pass's sums of the FIRE terms, row of cells by row
    /// of cells (the owned rows, in order), when `rows_summed`; else the
    /// integrator sums the terms of every particle itself.
    row_sums: Vec<forces::RowSums>,
    rows_summed: bool,
}

impl Work {
    /// The working state of the owned range `owned` with velocities `vel`
    /// (the centres are taken from the store at the first re-bin; forces,
    /// columns and lists are made by the first force pass).
    fn new(owned: Range<usize>, vel: Vec<[f32; 3]>) -> Self {
        Work {
            pos: Vec::new(),
            owned,
            vel,
            force: Vec::new(),
            single: forces::Single::default(),
            lists: forces::Lists::default(),
            levels: None,
            wide: forces::Wide::default(),
            row_sums: Vec::new(),
            rows_summed: false,
        }
    }
}

/// Bytes relaxation holds per owned sphere at its peak, without the halos,
/// plus what the allocator and the small columns add (12; measured: 93-95
/// bytes per sphere above the process's base for 6e5 and 1e6 monodisperse
/// spheres before the candidate lists). The peak is the larger of a
/// re-binning (the store's centres, ids and radii, velocities and forces,
/// and a scratch of 28 bytes for the sort's order and one new column: the
/// candidate lists' buffer when there are lists, which then costs nothing
/// more) and an iteration (the
/// store, velocities and forces, and either the single-precision columns
/// and the candidate lists at their budget, or, for a wide distribution on
/// levels of cells, the index, its single-precision columns and the lists). `mono`: one
/// radius for all (no radius column); `wide`: radii that span more than a
/// factor of two (levels of cells may be chosen); `lists`: with the
/// candidate lists (without them, what a relaxation needs at the least: 96
/// bytes for one radius, 104 with radii, 120 on levels of cells).
pub fn bytes_per_sphere(mono: bool, wide: bool, lists: bool) -> f64 {
    let radius = if mono { 0.0 } else { 8.0 };
    let store = 24.0 + 8.0 + radius;
    let rebin = store + (12.0 + 12.0) + 24.0 + 4.0;
    let single = 12.0 + radius / 2.0;
    let (list, wide_list) = match lists {
        true => (
            forces::LIST_BYTES_PER_SPHERE,
            forces::WIDE_LIST_BYTES_PER_SPHERE,
        ),
        false => (0.0, 0.0),
    };
    let iterate = store + (12.0 + 12.0) + single + list;
    let levels = if wide && !mono {
        store + (12.0 + 12.0) + forces::WIDE_BYTES_PER_SPHERE + wide_list
    } else {
        0.0
    };
    rebin.max(iterate).max(levels) + 12.0
}

/// [`bytes_per_sphere`] for spheres of the size distribution `sizes`.
pub fn bytes_per_sphere_of(sizes: &crate::psd::SizeDistribution, lists: bool) -> f64 {
    let wide = may_use_levels(sizes.r_min(), sizes.r_max());
    bytes_per_sphere(sizes.is_mono(), wide, lists)
}

/// Whether radii from `r_min` to `r_max` may be relaxed on levels of
/// cells (they span more than one size class).
pub fn may_use_levels(r_min: f64, r_max: f64) -> bool {
    crate::levels::class_of(r_max, r_min) > 0
}

/// A vector of `n` copies of `value`, or an error naming `what` when the
/// memory cannot be had.
fn try_filled<T: Clone>(n: usize, value: T, what: &str) -> crate::Result<Vec<T>> {
    crate::error::try_filled(n, value, &format!("relaxation ({what})"))
}

/// `r` on every rank, or an error on all when one rank fails (the others
/// would wait for it in a collective). Collective.
fn together<T>(comm: &dyn Comm, r: crate::Result<T>) -> crate::Result<T> {
    let failed = comm.max_f64(if r.is_err() { 1.0 } else { 0.0 }) > 0.0;
    match r {
        Ok(_) if failed => Err(crate::Error::OutOfMemory {
            what: "relaxation (on another rank)".into(),
            bytes: 0.0,
        }),
        r => r,
    }
}

/// Relaxes `particles` (owned particles and, on several ranks, their halo
/// ghosts, binned in `plan`'s cells) until the largest overlap is below
/// `params.tolerance` of the smaller radius, or `params.max_iterations` pass.
/// Returns the store in the same form, re-binned and sorted by (cell, id),
/// with fresh halos. Appends a row to `clock` every 100 iterations, and calls
/// `progress` (on every rank, with the same text) now and then.
pub fn relax(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    params: &RelaxParams,
    clock: &mut StageClock,
    progress: impl FnMut(&str),
) -> crate::Result<RelaxOutcome> {
    relax_with(plan, comm, particles, params, clock, progress, None)
}

/// [`relax`], writing checkpoints as `checkpoint` asks.
pub fn relax_with(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    params: &RelaxParams,
    clock: &mut StageClock,
    mut progress: impl FnMut(&str),
    checkpoint: Option<&crate::checkpoint::Checkpointing>,
) -> crate::Result<RelaxOutcome> {
    let owned = particles.owned(plan);
    let n_global = comm.sum_u64(owned.len() as u64);
    let packing_fraction = crate::measure::measure_fraction(plan, particles, comm, |_| true).1;
    let (r_min, r_max) = radius_range(plan, comm, particles);
    if n_global == 0 {
        clock.row(0, packing_fraction, 0, 0.0, 0);
        return Ok(RelaxOutcome {
            iterations: 0,
            max_overlap: 0.0,
            converged: true,
            stalled: false,
            growth_steps: 0,
            overlap_free_scale: 1.0,
            overlap_free_fraction: packing_fraction,
        });
    }
    let schedule = growth::Schedule::new(params.growth_steps, packing_fraction);
    let geo = Geometry::new(
        plan,
        r_min,
        r_max,
        schedule.map_or(1.0, |s| s.start),
        params.seed,
    );
    large_blocks_mapped();
    let mut work = Work::new(owned.clone(), Vec::new());
    work.lists.disabled = !params.lists;
    work.levels = choose_levels(plan, comm, particles, r_max);
    say_levels(&work, &mut progress);
    work.vel = together(comm, try_filled(owned.len(), [0.0f32; 3], "velocities"))?;
    // Bin exactly and sort by (cell, id) whatever the input's state, and
    // bring the halos up to date.
    migrate::rebin(plan, comm, particles, &mut work)?;
    let one_radius = r_min == r_max;
    let dt = fire::first_step(one_radius, schedule.is_some(), params.gravity.is_some());
    let fire = fire::Fire::new(n_global, r_min, dt);
    let figures = (n_global, packing_fraction, params.seed);
    let mut m = descent::Minimiser::new(
        plan, comm, particles, work, geo, fire, clock, progress, figures,
    )?;
    m.checkpoint_with(checkpoint);
    drive(m, schedule, params, None)
}

/// Continues the relaxation `resumed` from its checkpoint ([`checkpoint::read`]):
/// the store is rebuilt on this run's ranks as it was binned, and the run goes on where
/// the checkpoint was taken, to the same bits as if it had never stopped.
/// `particles` receives the store; `clock` should hold the trace so far.
#[allow(clippy::too_many_arguments)]
pub fn resume(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    resumed: checkpoint::Resumed,
    params: &RelaxParams,
    clock: &mut StageClock,
    mut progress: impl FnMut(&str),
    checkpoint: Option<&crate::checkpoint::Checkpointing>,
) -> crate::Result<RelaxOutcome> {
    let checkpoint::Resumed {
        particles: store,
        velocity,
        state,
        ..
    } = resumed;
    *particles = store;
    let (r_min, r_max) = radius_range(plan, comm, particles);
    let schedule = growth::Schedule::new(params.growth_steps, state.fraction);
    let mut geo = Geometry::new(
        plan,
        r_min,
        r_max,
        schedule.map_or(1.0, |s| s.start),
        params.seed,
    );
    geo.scale = state.scale;
    large_blocks_mapped();
    let mut work = Work::new(particles.owned(plan), Vec::new());
    work.lists.disabled = !params.lists;
    work.levels = choose_levels(plan, comm, particles, r_max);
    say_levels(&work, &mut progress);
    // The checkpoint's store is binned as the uninterrupted run's was at
    // that iteration: take it up as it is (a re-bin would re-order the
    // force sums), building the halos.
    migrate::adopt(plan, comm, particles, velocity, &mut work)?;
    let figures = (state.n_global, state.fraction, params.seed);
    let mut m = descent::Minimiser::new(
        plan,
        comm,
        particles,
        work,
        geo,
        state.fire.clone(),
        clock,
        progress,
        figures,
    )?;
    m.restore(&state);
    m.checkpoint_with(checkpoint);
    drive(m, schedule, params, Some(state.position))
}

/// The levels of cells for the radii of `particles` (the same on every
/// rank), or `None` when the single grid is the better choice.
/// Collective.
fn choose_levels(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &Particles,
    r_max: f64,
) -> Option<crate::levels::Levels> {
    let levels = crate::near::choose(plan, comm, particles, r_max);
    (!levels.is_single()).then_some(levels)
}

/// Tells which neighbour search the force kernel runs, when it is levels of
/// cells.
fn say_levels(work: &Work, progress: &mut impl FnMut(&str)) {
    if let Some(levels) = &work.levels {
        let tops: Vec<String> = (0..levels.len())
            .map(|l| format!("{:.4}", levels.upper(l)))
            .collect();
        progress(&format!(
            "neighbour search on {} levels of cells (largest radius of each: {})",
            levels.len(),
            tops.join(", ")
        ));
    }
}

/// The smallest and largest radius of the owned spheres (global).
fn radius_range(plan: &Plan, comm: &dyn Comm, particles: &Particles) -> (f64, f64) {
    let (lo, hi) = particles
        .owned(plan)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), i| {
            let r = particles.r(i);
            (lo.min(r), hi.max(r))
        });
    (comm.min_f64(lo), comm.max_f64(hi))
}

/// Runs the descents (the schedule, or one) from the start or from a
/// checkpoint's position, and ends the relaxation.
fn drive<P: FnMut(&str)>(
    mut m: descent::Minimiser<'_, P>,
    schedule: Option<growth::Schedule>,
    params: &RelaxParams,
    at: Option<checkpoint::Position>,
) -> crate::Result<RelaxOutcome> {
    let packing_fraction = m.fraction;
    let settled = match params.gravity {
        Some(axis) => settle::settle(&mut m, params, axis)?,
        None => descent::End::Converged,
    };
    let (end, growth_steps) = match schedule {
        _ if settled != descent::End::Converged => (settled, 0),
        Some(schedule) => (growth::grow(&mut m, &schedule, params, at)?, schedule.steps),
        None => {
            let mut stall = at.and_then(|a| a.stall).unwrap_or_default();
            let limit = params.max_iterations;
            (
                m.descend(params.tolerance, limit, Some(&mut stall), true)?,
                0,
            )
        }
    };
    let (iterations, max_overlap, scale) = (m.iteration, m.max_overlap, m.geo.scale);
    m.finish()?;
    let converged = end == descent::End::Converged;
    let free = if converged {
        1.0
    } else {
        growth::overlap_free_scale(scale, max_overlap).min(1.0)
    };
    Ok(RelaxOutcome {
        iterations,
        max_overlap,
        converged,
        stalled: end == descent::End::Stalled,
        growth_steps,
        overlap_free_scale: free,
        overlap_free_fraction: packing_fraction * free * free * free,
    })
}

/// Keeps every large block of the C allocator in its own mapping. The
/// columns of the store come and go at every re-binning; once a large block
/// has been freed, glibc's malloc raises its mapping threshold and serves
/// the next ones from its heap, whose holes stay resident (measured: 140 MB
/// instead of 120 MB peak for 10^6 spheres). A fixed threshold returns each
/// column to the system when it is dropped. Process-wide, and harmless to
/// the other stages (their large vectors are mapped as before).
fn large_blocks_mapped() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        const M_MMAP_THRESHOLD: i32 = -3;
        // SAFETY: a plain glibc call with valid arguments.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 1 << 20);
        }
    }
}

/// One relaxation iteration at a time, for the benches: not part of the API.
#[doc(hidden)]
pub mod bench;
