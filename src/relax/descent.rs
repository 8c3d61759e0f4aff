//! One descent of the overlap energy at a fixed growth factor: FIRE steps,
//! a re-binning when some particle strayed too far (a halo refresh
//! otherwise), the forces, until the largest overlap is below a tolerance,
//! an iteration limit is reached, or (when asked) progress stops.
//!
//! A plain relaxation is one descent at growth factor 1; the growth
//! schedule ([`super::growth`]) strings loose descents at growing factors
//! together and ends with a tight one at 1. The [`Minimiser`] carries
//! everything between descents: the positions and velocities, the FIRE
//! state (time step, mixing), the iteration count, the trace and the
//! progress lines, so that a schedule is one continuous run.
//!
//! Every decision (stop, re-bin, stall) is taken on global maxima or exact
//! integer sums, so every rank takes the same one.

use super::checkpoint::{self, State};
use super::fire::Fire;
use super::forces::{self, Overlaps};
use super::{migrate, Geometry, Work, PROGRESS_EVERY, ROW_EVERY};
use crate::checkpoint::Checkpointing;
use crate::comm::Comm;
use crate::ghost;
use crate::particles::Particles;
use crate::plan::Plan;
use crate::trace::StageClock;

/// Why a descent ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum End {
    /// The largest overlap is below the tolerance.
    Converged,
    /// The iteration limit was reached.
    OutOfTime,
    /// Neither the largest overlap nor the overlapping pairs fell for long.
    Stalled,
}

/// A relaxation in progress (collective: every rank holds one and calls
/// the same methods in the same order).
pub(super) struct Minimiser<'a, P: FnMut(&str)> {
    pub plan: &'a Plan,
    pub comm: &'a dyn Comm,
    pub particles: &'a mut Particles,
    pub work: Work,
    pub geo: Geometry,
    pub fire: Fire,
    stats: Overlaps,
    /// Largest overlap of the grown spheres, relative to the smaller
    /// (grown) radius of the pair (global).
    pub max_overlap: f64,
    /// Iterations run so far, over all descents.
    pub iteration: u64,
    pub rebins: u64,
    /// The iteration of the last re-bin.
    pub last_rebin: u64,
    /// Owned particles moved by the last step (local).
    pub moved: u64,
    /// The iterations of the last trace row and progress line (none twice).
    pub last_row: Option<u64>,
    pub last_said: Option<u64>,
    pub clock: &'a mut StageClock,
    progress: P,
    pub n_global: u64,
    /// Packing fraction at growth factor 1.
    pub fraction: f64,
    seed: u64,
    /// The growth step running (the schedule's step count in its final
    /// descent; 0 without a schedule).
    pub step: u64,
    checkpoint: Option<&'a Checkpointing>,
    /// When the last checkpoint was written (or checkpointing began): rank
    /// 0's clock decides for every rank.
    last_checkpoint: std::time::Instant,
    /// `PACKGEN_FAIL_AT` is set (see [`crate::fault`]).
    fault_armed: bool,
    /// While a bed settles: a descent ends (converged) once the largest
    /// `|F|^2 / m` is below this (the spheres are at rest).
    pub rest: Option<f64>,
    /// The largest `|F|^2 / m` of the last force pass (global; kept only
    /// while `rest` is set).
    max_force2: f64,
    /// When this rank last printed a progress line (see [`Self::tick`]).
    said_at: std::time::Instant,
}

impl<'a, P: FnMut(&str)> Minimiser<'a, P> {
    /// A relaxation of `particles` (binned and sorted, halos fresh) at
    /// growth factor `geo.scale`: computes the first forces.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        plan: &'a Plan,
        comm: &'a dyn Comm,
        particles: &'a mut Particles,
        mut work: Work,
        geo: Geometry,
        fire: Fire,
        clock: &'a mut StageClock,
        progress: P,
        (n_global, fraction, seed): (u64, f64, u64),
    ) -> crate::Result<Self> {
        let stats = super::together(comm, forces::forces(plan, particles, &mut work, &geo, seed))?;
        let max_overlap = comm.max_f64(stats.max_overlap);
        Ok(Minimiser {
            plan,
            comm,
            particles,
            work,
            geo,
            fire,
            stats,
            max_overlap,
            iteration: 0,
            rebins: 1,
            last_rebin: 0,
            moved: 0,
            last_row: None,
            last_said: None,
            clock,
            progress,
            n_global,
            fraction,
            seed,
            step: 0,
            checkpoint: None,
            last_checkpoint: std::time::Instant::now(),
            fault_armed: std::env::var_os(crate::fault::VARIABLE).is_some(),
            rest: None,
            max_force2: f64::INFINITY,
            said_at: std::time::Instant::now(),
        })
    }

    /// Writes checkpoints as `c` asks from now on.
    pub fn checkpoint_with(&mut self, c: Option<&'a Checkpointing>) {
        self.checkpoint = c.filter(|c| c.every > 0.0);
        self.last_checkpoint = std::time::Instant::now();
    }

    /// Takes up the counters of a checkpoint (its store rebuilt, the forces
    /// of its centres computed). Call before [`Self::checkpoint_with`].
    pub fn restore(&mut self, s: &State) {
        self.iteration = s.iteration;
        self.rebins = s.rebins;
        self.last_rebin = s.last_rebin;
        // The sum over the ranks is what the trace uses: rank 0 holds it.
        self.moved = if self.comm.rank() == 0 { s.moved } else { 0 };
        self.last_row = s.last_row;
        self.last_said = s.last_said;
        self.step = s.position.step;
    }

    /// Sets the growth factor (the pair law sees radii `scale * r`) and
    /// computes the forces of the grown spheres.
    pub fn set_scale(&mut self, scale: f64) -> crate::Result<()> {
        self.geo.scale = scale;
        let stats = forces::forces(
            self.plan,
            self.particles,
            &mut self.work,
            &self.geo,
            self.seed,
        );
        self.stats = super::together(self.comm, stats)?;
        self.max_overlap = self.comm.max_f64(self.stats.max_overlap);
        Ok(())
    }

    /// Sets gravity (see [`super::settle`]) and computes the forces with
    /// (or without) the weights.
    pub fn set_gravity(&mut self, gravity: Option<(usize, f64)>) -> crate::Result<()> {
        self.geo.gravity = gravity;
        self.set_scale(self.geo.scale)?;
        self.max_force2 = self.comm.max_f64(self.stats.max_force2);
        Ok(())
    }

    /// Packing fraction of the grown spheres.
    pub fn grown_fraction(&self) -> f64 {
        let s = self.geo.scale;
        self.fraction * s * s * s
    }

    /// Descends until the largest overlap is below `tolerance`, or the
    /// iteration count reaches `limit`, or (with `stall`) progress stops.
    /// A trace row every [`ROW_EVERY`] iterations (and at the end when
    /// `last`), a progress line every [`PROGRESS_EVERY`] (and at the end
    /// when `last`).
    pub fn descend(
        &mut self,
        tolerance: f64,
        limit: u64,
        mut stall: Option<&mut Stall>,
        last: bool,
    ) -> crate::Result<End> {
        loop {
            let at_rest = self.rest.is_some_and(|r| self.max_force2 < r);
            let converged = self.max_overlap < tolerance || at_rest;
            let out_of_time = self.iteration >= limit;
            let row_due = self.iteration.is_multiple_of(ROW_EVERY);
            let mut stalled = false;
            if row_due || (last && (converged || out_of_time)) {
                let pairs = self.comm.sum_u64(self.stats.pair_ends) / 2;
                let moved = self.comm.sum_u64(self.moved);
                if self.last_row != Some(self.iteration) {
                    let phi = self.grown_fraction();
                    let (n, o) = (self.n_global, self.max_overlap);
                    self.clock.row(n, phi, pairs, o, moved);
                    self.last_row = Some(self.iteration);
                }
                if let Some(stall) = stall.as_deref_mut() {
                    stalled = row_due && stall.check(self.iteration, self.max_overlap, pairs);
                    stalled &= !converged;
                }
                let done = last && (converged || out_of_time || stalled);
                if self.iteration.is_multiple_of(PROGRESS_EVERY) || done {
                    self.say(pairs, stalled);
                }
            } else {
                self.tick();
            }
            if converged {
                return Ok(End::Converged);
            }
            if out_of_time {
                return Ok(End::OutOfTime);
            }
            if stalled {
                return Ok(End::Stalled);
            }
            if self.iterate()? {
                let c = self
                    .checkpoint
                    .expect("a checkpoint is due only when asked for");
                let clock = std::time::Instant::now();
                checkpoint::write(self, c, limit, stall.as_deref())?;
                self.last_checkpoint = std::time::Instant::now();
                let line = format!(
                    "relax: checkpoint at iteration {} in {} ({:.2} s)",
                    self.iteration,
                    c.path.display(),
                    clock.elapsed().as_secs_f64()
                );
                (self.progress)(&line);
            }
            if self.fault_armed {
                let stage = format!("relax-iteration-{}", self.iteration);
                crate::fault::at_stage(self.comm, &stage)?;
            }
        }
    }

    /// One iteration: a FIRE step, a re-bin or a halo refresh, the forces.
    /// True when a checkpoint is due after it: rank 0's clock says so to
    /// every rank in the reduction that decides the re-bin (no collective
    /// of its own).
    fn iterate(&mut self) -> crate::Result<bool> {
        let (plan, comm) = (self.plan, self.comm);
        let (p, w, g) = (&mut *self.particles, &mut self.work, &self.geo);
        let stepped = self.fire.step(plan, comm, p, w, g, &self.stats);
        self.moved = stepped.moved;
        w.lists.moved_owned = stepped.listed;
        self.iteration += 1;
        let due = self.checkpoint.is_some_and(|c| {
            comm.rank() == 0 && self.last_checkpoint.elapsed().as_secs_f64() >= c.every
        });
        let (drift, due) = comm.max_f64_pair(stepped.drift, if due { 1.0 } else { 0.0 });
        let rebin = drift > 1.0;
        if rebin {
            migrate::rebin(plan, comm, p, w)?;
            self.rebins += 1;
            self.last_rebin = self.iteration;
        } else {
            ghost::refresh_halo(plan, comm, p, &mut w.pos);
        }
        self.stats = super::together(comm, forces::forces(plan, p, w, g, self.seed))?;
        self.max_overlap = comm.max_f64(self.stats.max_overlap);
        if self.rest.is_some() {
            self.max_force2 = comm.max_f64(self.stats.max_force2);
        }
        Ok(due > 0.0)
    }

    /// A short progress line when [`TICK_SECONDS`] passed since the last
    /// one: at 10^8 spheres an iteration takes seconds, and the
    /// [`PROGRESS_EVERY`] lines come hours apart. Rank 0's clock decides
    /// (only rank 0 prints), and it needs no collective (no pair count),
    /// so it changes nothing else.
    fn tick(&mut self) {
        if self.comm.rank() != 0 || self.said_at.elapsed().as_secs_f64() < TICK_SECONDS {
            return;
        }
        let line = format!(
            "relax: iteration {}: max overlap {:.3e} of the smaller radius, time step {:.3}, {} re-bins, {}, {:.2} s",
            self.iteration,
            self.max_overlap,
            self.fire.dt,
            self.rebins,
            self.lists_said(),
            self.clock.elapsed(),
        );
        self.said_at = std::time::Instant::now();
        (self.progress)(&line);
    }

    /// What the progress lines say of the candidate lists: the force passes
    /// that built them on this rank (each rank decides from its own
    /// particles; the lists change no bit), and the rows of cells whose
    /// lists did not fit (they ran the exact test). A build of the lists on
    /// levels of cells (wide distributions) counts as one too.
    fn lists_said(&self) -> String {
        let lists = &self.work.lists;
        match lists.rows_over {
            0 => format!("{} list builds", lists.builds),
            over => format!(
                "{} list builds ({over} rows over the list budget)",
                lists.builds
            ),
        }
    }

    /// A progress line (the same text on every rank but the list builds,
    /// each rank's own; rank 0's line is the one printed).
    fn say(&mut self, pairs: u64, stalled: bool) {
        if self.last_said == Some(self.iteration) {
            return;
        }
        self.last_said = Some(self.iteration);
        let growth = if self.geo.scale != 1.0 {
            format!(
                "radii x {:.5} (nominal fraction {:.4}), ",
                self.geo.scale,
                self.grown_fraction()
            )
        } else {
            String::new()
        };
        self.said_at = std::time::Instant::now();
        let line = format!(
            "relax: iteration {}: {growth}max overlap {:.3e} of the smaller radius, {pairs} overlapping pairs, time step {:.3}, {} re-bins, {}, {:.2} s{}",
            self.iteration,
            self.max_overlap,
            self.fire.dt,
            self.rebins,
            self.lists_said(),
            self.clock.elapsed(),
            if stalled { " (no progress: stopped)" } else { "" }
        );
        (self.progress)(&line);
    }

    /// Ends the relaxation: every particle in the cell its centre lies in,
    /// the positions back in the store.
    pub fn finish(mut self) -> crate::Result<()> {
        migrate::rebin(self.plan, self.comm, self.particles, &mut self.work)?;
        self.particles.position = std::mem::take(&mut self.work.pos);
        Ok(())
    }
}

/// Seconds between progress lines at least (see [`Minimiser::tick`]).
pub(super) const TICK_SECONDS: f64 = 60.0;

/// Iterations without progress after which relaxation stops: at least this,
/// and at least a quarter of the iterations so far.
const STALL_WINDOW: u64 = 20_000;

/// Watches for progress: the largest overlap or the number of overlapping
/// pairs falling by a tenth. A packing jammed above the density these
/// spheres can reach keeps both on a plateau for ever.
#[derive(Debug, Clone, Copy)]
pub(super) struct Stall {
    pub best_overlap: f64,
    pub best_pairs: u64,
    pub since: u64,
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
    pub fn check(&mut self, iteration: u64, max_overlap: f64, pairs: u64) -> bool {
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
