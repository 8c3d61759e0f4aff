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
//! * [`forces`]: Verlet neighbour lists built from the cells, the pair force
//!   and the overlap statistics;
//! * [`fire`]: the integrator and its exact (fixed-point) global sums;
//! * [`migrate`]: re-binning into cells sorted by (cell, id), migration of
//!   particles to the neighbour rank owning their new plane, halo rebuild.
//!
//! Determinism: a particle's force sums its neighbours in list order, and the
//! list is built in (cell, id) order from positions only; the integrator is
//! per particle except for the FIRE power and norms, which are fixed-point
//! integer sums, and the decisions to re-bin or stop, which are maxima. So
//! the result is the same bits for any number of ranks or threads.
//!
//! Between re-bins a particle may drift at most `skin` from where it was
//! binned; the cell edge leaves room for that (the grid of a relaxing run is
//! built with a cell edge of `max_diameter * (1 + RELAX_SKIN)`).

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
/// The margin `RELAX_SKIN * max_diameter` is what particles may drift
/// between re-binnings. (A grid without it still works, but re-bins at every
/// iteration.)
pub const RELAX_SKIN: f64 = 0.2;

/// Default `--overlap-tolerance`: relative to the smaller radius of a pair.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;

/// Default `--max-iterations`.
pub const DEFAULT_MAX_ITERATIONS: u64 = 200_000;

/// Iterations between trace rows.
const ROW_EVERY: u64 = 100;
/// Iterations between progress lines.
const PROGRESS_EVERY: u64 = 250;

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
}

/// The lengths relaxation works with (global, the same on every rank).
#[derive(Debug, Clone, Copy)]
struct Geometry {
    /// The energy sees radii `r * inflate`.
    inflate: f64,
    /// Largest drift from the binned position before a re-bin.
    skin: f64,
    /// Smallest radius (masses are relative to it).
    r_min: f64,
    /// Largest step of a particle in one iteration is `step * r`.
    step: f64,
}

/// TEMPORARY tuning hook: `PACKGEN_RELAX_<NAME>` overrides a constant.
pub(crate) fn tune(name: &str, default: f64) -> f64 {
    std::env::var(format!("PACKGEN_RELAX_{name}"))
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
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
        let h = (0..3)
            .filter(|&a| g.n[a] > 3 || (g.n[a] == 3 && !g.periodic[a]))
            .map(|a| g.h[a])
            .fold(f64::INFINITY, f64::min);
        // Room in a cell beyond the largest (inflated) contact distance: the
        // drift of both partners of a pair must fit in it.
        let d_max = 2.0 * r_max;
        let room = (h - d_max).max(0.0);
        let inflate = tune("INFLATE", INFLATE).min(0.25 * room / d_max);
        let room = (h - d_max * (1.0 + inflate)).max(0.0);
        // Skin for the Verlet lists: larger means fewer re-bins but longer
        // lists. Scale with the mean-ish size, not the largest, so that wide
        // size ratios keep short lists for the small spheres.
        let skin = (0.5 * room)
            .min(0.4 * (r_min * r_max).sqrt())
            .min(0.2 * r_max);
        Geometry {
            inflate: 1.0 + inflate,
            skin,
            r_min,
            step: tune("STEP", STEP),
        }
    }
}

/// The working state: positions of every held particle (taken out of the
/// store while relaxing), and the integrator state of the owned ones.
struct Work {
    /// Centres of every held particle (owned and ghost), in store order.
    pos: Vec<[f64; 3]>,
    /// The owned particles' range in the store.
    owned: Range<usize>,
    /// Velocities of the owned particles.
    vel: Vec<[f64; 3]>,
    /// Forces on the owned particles.
    force: Vec<[f64; 3]>,
    /// FIRE terms of the owned particles: `F . v`, `|F|^2 / m`, `m |v|^2`.
    terms: Vec<[f64; 3]>,
    /// Inverse masses of the owned particles.
    inv_mass: Vec<f64>,
    /// Positions of the owned particles when last binned.
    anchor: Vec<[f64; 3]>,
    /// Neighbour candidates of the owned particles.
    list: forces::NeighbourList,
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
) -> RelaxOutcome {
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
        return RelaxOutcome {
            iterations: 0,
            max_overlap: 0.0,
            converged: true,
        };
    }
    let geo = Geometry::new(plan, r_min, r_max);
    let prof = std::env::var("PACKGEN_RELAX_PROFILE").is_ok();
    let mut tt = [0.0f64; 4];
    let mut work = Work {
        pos: Vec::new(),
        owned: owned.clone(),
        vel: vec![[0.0; 3]; owned.len()],
        force: Vec::new(),
        terms: Vec::new(),
        inv_mass: Vec::new(),
        anchor: Vec::new(),
        list: forces::NeighbourList::default(),
    };
    // Bin exactly and sort by (cell, id) whatever the input's state.
    migrate::rebin(plan, comm, particles, &mut work, &geo);
    let mut fire = fire::Fire::new(n_global);
    let mut rebins = 1u64;
    let mut iteration = 0u64;
    let mut moved = 0u64;
    let mut stats = forces::forces(plan, particles, &mut work, &geo, params.seed);
    let mut max_overlap = comm.max_f64(stats.max_overlap);
    let row = |clock: &mut StageClock, stats: &forces::Overlaps, max_overlap: f64, moved: u64| {
        clock.row(
            n_global,
            packing_fraction,
            comm.sum_u64(stats.pairs),
            max_overlap,
            comm.sum_u64(moved),
        );
    };
    loop {
        let done = max_overlap < params.tolerance || iteration >= params.max_iterations;
        if iteration % ROW_EVERY == 0 || done {
            row(clock, &stats, max_overlap, moved);
        }
        if iteration % PROGRESS_EVERY == 0 || done {
            let pairs = comm.sum_u64(stats.pairs);
            progress(&format!(
                "relax: iteration {iteration:>7}: max overlap {max_overlap:.3e}, {pairs} overlapping pairs, dt {:.3}, {rebins} re-bins, {:.2} s",
                fire.dt,
                clock.elapsed()
            ));
        }
        if done {
            break;
        }
        let t = std::time::Instant::now();
        moved = fire.step(plan, comm, particles, &mut work, &geo, &stats);
        iteration += 1;
        tt[0] += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let drift = comm.max_f64(migrate::max_drift(plan, &work));
        tt[1] += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        if drift > geo.skin {
            migrate::rebin(plan, comm, particles, &mut work, &geo);
            rebins += 1;
        } else {
            ghost::refresh_halo(plan, comm, particles, &mut work.pos);
        }
        tt[2] += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        stats = forces::forces(plan, particles, &mut work, &geo, params.seed);
        tt[3] += t.elapsed().as_secs_f64();
        if prof && iteration % 50 == 0 {
            eprintln!(
                "prof: step {:.3} drift {:.3} rebin {:.3} forces {:.3}; list {} geo {:?}",
                tt[0],
                tt[1],
                tt[2],
                tt[3],
                work.list.entries(),
                geo
            );
        }
        max_overlap = comm.max_f64(stats.max_overlap);
    }
    // Leave every particle in the cell its centre lies in.
    let drift = comm.max_f64(migrate::max_drift(plan, &work));
    if drift > 0.0 {
        migrate::rebin(plan, comm, particles, &mut work, &geo);
    }
    particles.position = std::mem::take(&mut work.pos);
    RelaxOutcome {
        iterations: iteration,
        max_overlap,
        converged: max_overlap < params.tolerance,
    }
}
