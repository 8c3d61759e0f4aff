//! Relaxation: spheres placed at the count a target packing fraction needs
//! (with overlaps) are pushed apart until the largest overlap is below a
//! tolerance. Radii never change.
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

mod fire;
mod forces;
mod migrate;
#[cfg(test)]
mod tests;

use crate::comm::Comm;
use crate::ghost;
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
const ROW_EVERY: u64 = 100;
/// Iterations between progress lines.
const PROGRESS_EVERY: u64 = 1000;

/// What relaxation is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelaxParams {
    /// Largest overlap accepted, relative to the smaller radius of a pair.
    pub tolerance: f64,
    /// Iterations after which relaxation gives up.
    pub max_iterations: u64,
    /// Seed of the tie-break directions of coincident centres.
    pub seed: u64,
}

impl Default for RelaxParams {
    fn default() -> Self {
        RelaxParams {
            tolerance: DEFAULT_TOLERANCE,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            seed: 1,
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
    /// Largest step of a particle in one iteration is `step * r`.
    step: f64,
}

/// Inflation of the radii the energy sees, relative (the real spheres end
/// separated by about this fraction of a radius).
const INFLATE: f64 = 1e-3;
/// Largest step per iteration, relative to the particle's radius.
const STEP: f64 = 0.1;

impl Geometry {
    fn new(plan: &Plan, r_min: f64, r_max: f64) -> Self {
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
        let room = (h - d_max * (1.0 + inflate)).max(0.0);
        Geometry {
            inflate: 1.0 + inflate,
            skin_cap: 0.5 * room,
            limited,
            r_min,
            step: STEP,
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
}

/// Bytes relaxation holds per owned sphere at its peak (a re-binning: the
/// store's centres, ids and radii, velocities and forces, the new copy of
/// the centres and the sort's order), without the halos, plus what the
/// allocator and the small columns add (measured: 93-95 bytes per sphere
/// above the process's base for 6e5 and 1e6 monodisperse spheres). `mono`:
/// one radius for all (no radius column).
pub fn bytes_per_sphere(mono: bool) -> f64 {
    let radius = if mono { 0.0 } else { 8.0 };
    // store: centre, id, radius; work: velocity, force; re-bin: the new
    // centres, the order; slack.
    (24.0 + 8.0 + radius) + (12.0 + 12.0) + 24.0 + 4.0 + 12.0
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

/// [`try_with_capacity`] on every rank, failing on all if on one.
/// Collective.
fn alloc<T>(comm: &dyn Comm, n: usize, what: &str) -> crate::Result<Vec<T>> {
    together(comm, try_with_capacity(n, what))
}

/// An empty vector with room for `n`, or an error naming `what`.
fn try_with_capacity<T>(n: usize, what: &str) -> crate::Result<Vec<T>> {
    crate::error::try_with_capacity(n, &format!("relaxation ({what})"))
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
    mut progress: impl FnMut(&str),
) -> crate::Result<RelaxOutcome> {
    let owned = particles.owned(plan);
    let n_global = comm.sum_u64(owned.len() as u64);
    let (packing_fraction, r_min, r_max) = {
        let (_, phi) = crate::measure::measure_fraction(plan, particles, comm, |_| true);
        let (lo, hi) = owned.clone().fold((f64::INFINITY, 0.0f64), |(lo, hi), i| {
            let r = particles.r(i);
            (lo.min(r), hi.max(r))
        });
        (phi, comm.min_f64(lo), comm.max_f64(hi))
    };
    if n_global == 0 {
        clock.row(0, packing_fraction, 0, 0.0, 0);
        return Ok(RelaxOutcome {
            iterations: 0,
            max_overlap: 0.0,
            converged: true,
            stalled: false,
        });
    }
    let geo = Geometry::new(plan, r_min, r_max);
    large_blocks_mapped();
    let mut work = Work {
        pos: Vec::new(),
        owned: owned.clone(),
        vel: Vec::new(),
        force: Vec::new(),
    };
    work.vel = together(comm, try_filled(owned.len(), [0.0f32; 3], "velocities"))?;
    // Bin exactly and sort by (cell, id) whatever the input's state, and
    // bring the halos up to date.
    migrate::rebin(plan, comm, particles, &mut work)?;
    let mut fire = fire::Fire::new(n_global, r_min);
    let mut rebins = 1u64;
    let mut iteration = 0u64;
    let mut moved = 0u64;
    let mut stall = Stall::default();
    let mut stats = forces::forces(plan, particles, &mut work, &geo, params.seed);
    let mut max_overlap = comm.max_f64(stats.max_overlap);
    let stalled = loop {
        let converged = max_overlap < params.tolerance;
        let out_of_time = iteration >= params.max_iterations;
        let row_due = iteration % ROW_EVERY == 0;
        let mut stalled = false;
        if row_due || converged || out_of_time {
            let pairs = comm.sum_u64(stats.pair_ends) / 2;
            clock.row(
                n_global,
                packing_fraction,
                pairs,
                max_overlap,
                comm.sum_u64(moved),
            );
            stalled = row_due && stall.check(iteration, max_overlap, pairs) && !converged;
            let done = converged || out_of_time || stalled;
            if iteration % PROGRESS_EVERY == 0 || done {
                progress(&format!(
                    "relax: iteration {iteration}: max overlap {max_overlap:.3e} of the smaller radius, {pairs} overlapping pairs, time step {:.3}, {rebins} re-bins, {:.2} s{}",
                    fire.dt,
                    clock.elapsed(),
                    if stalled { " (no progress: stopped)" } else { "" }
                ));
            }
        }
        if converged || out_of_time || stalled {
            break stalled;
        }
        moved = fire.step(plan, comm, particles, &mut work, &geo, &stats);
        iteration += 1;
        if comm.max_f64(migrate::max_drift(plan, particles, &work, &geo)) > 1.0 {
            migrate::rebin(plan, comm, particles, &mut work)?;
            rebins += 1;
        } else {
            ghost::refresh_halo(plan, comm, particles, &mut work.pos);
        }
        stats = forces::forces(plan, particles, &mut work, &geo, params.seed);
        max_overlap = comm.max_f64(stats.max_overlap);
    };
    // Leave every particle in the cell its centre lies in.
    migrate::rebin(plan, comm, particles, &mut work)?;
    particles.position = std::mem::take(&mut work.pos);
    Ok(RelaxOutcome {
        iterations: iteration,
        max_overlap,
        converged: max_overlap < params.tolerance,
        stalled,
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

/// Iterations without progress after which relaxation stops: at least this,
/// and at least a quarter of the iterations so far.
const STALL_WINDOW: u64 = 20_000;

/// Watches for progress: the largest overlap or the number of overlapping
/// pairs falling by a tenth. A packing jammed above the density these
/// spheres can reach keeps both on a plateau for ever.
#[derive(Debug)]
struct Stall {
    best_overlap: f64,
    best_pairs: u64,
    since: u64,
}

impl Default for Stall {
    fn default() -> Self {
        Stall {
            best_overlap: f64::INFINITY,
            best_pairs: u64::MAX,
            since: 0,
        }
    }
}

impl Stall {
    /// Records the figures of `iteration`; true when progress has stopped.
    fn check(&mut self, iteration: u64, max_overlap: f64, pairs: u64) -> bool {
        let mut better = false;
        if max_overlap < 0.9 * self.best_overlap {
            self.best_overlap = max_overlap;
            better = true;
        }
        if (pairs as f64) < 0.9 * self.best_pairs as f64 {
            self.best_pairs = pairs;
            better = true;
        }
        if better {
            self.since = iteration;
        }
        iteration - self.since >= STALL_WINDOW.max(iteration / 4)
    }
}

/// One relaxation iteration at a time, for the benches: not part of the API.
#[doc(hidden)]
pub mod bench {
    use super::*;

    /// A relaxation in progress on one process (owned particles only).
    #[derive(Clone)]
    pub struct Relaxing {
        particles: Particles,
        work: Work,
        fire: fire::Fire,
        geo: Geometry,
        stats: forces::Overlaps,
        seed: u64,
    }

    impl Relaxing {
        /// Bins `particles` (placed in `plan`'s cells) and computes the first
        /// forces.
        pub fn new(plan: &Plan, comm: &dyn Comm, mut particles: Particles, seed: u64) -> Self {
            let owned = particles.owned(plan);
            let (lo, hi) = owned.clone().fold((f64::INFINITY, 0.0f64), |(lo, hi), i| {
                let r = particles.r(i);
                (lo.min(r), hi.max(r))
            });
            let geo = Geometry::new(plan, lo, hi);
            let mut work = Work {
                pos: Vec::new(),
                owned: owned.clone(),
                vel: vec![[0.0; 3]; owned.len()],
                force: Vec::new(),
            };
            migrate::rebin(plan, comm, &mut particles, &mut work).unwrap();
            let stats = forces::forces(plan, &particles, &mut work, &geo, seed);
            Relaxing {
                fire: fire::Fire::new(owned.len() as u64, lo),
                particles,
                work,
                geo,
                stats,
                seed,
            }
        }

        /// One iteration: a FIRE step, a re-bin if some particle strayed
        /// too far, the forces. Returns the largest overlap.
        pub fn iteration(&mut self, plan: &Plan, comm: &dyn Comm) -> f64 {
            let (p, w, g) = (&mut self.particles, &mut self.work, &self.geo);
            self.fire.step(plan, comm, p, w, g, &self.stats);
            if migrate::max_drift(plan, p, w, g) > 1.0 {
                migrate::rebin(plan, comm, p, w).unwrap();
            }
            self.stats = forces::forces(plan, p, w, g, self.seed);
            self.stats.max_overlap
        }
    }
}
