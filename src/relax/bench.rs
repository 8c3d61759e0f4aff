//! One relaxation iteration at a time, for the benches and the tests that
//! compare kernels: not part of the API.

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
        let (lo, hi) = radius_range(plan, comm, &particles);
        let geo = Geometry::new(plan, lo, hi, 1.0, 1);
        let mut work = Work::new(owned.clone(), vec![[0.0; 3]; owned.len()]);
        work.levels = choose_levels(plan, comm, &particles, hi);
        migrate::rebin(plan, comm, &mut particles, &mut work).unwrap();
        let stats = forces::forces(plan, &particles, &mut work, &geo, seed).unwrap();
        Relaxing {
            fire: fire::Fire::new(
                owned.len() as u64,
                lo,
                fire::first_step(lo == hi, false, false),
            ),
            particles,
            work,
            geo,
            stats,
            seed,
        }
    }

    /// The same relaxation without candidate lists (the prefilter at
    /// every pass): for the test that the lists change no bit.
    pub fn without_lists(mut self) -> Self {
        self.work.lists.disabled = true;
        self.work.lists.clear();
        self
    }

    /// The same relaxation on the single grid (no levels of cells),
    /// its forces recomputed: for the test that the levels find the
    /// same pairs.
    pub fn without_levels(mut self, plan: &Plan) -> Self {
        self.work.levels = None;
        self.work.wide.clear();
        let (p, w, g) = (&self.particles, &mut self.work, &self.geo);
        self.stats = forces::forces(plan, p, w, g, self.seed).unwrap();
        self
    }

    /// Levels of cells the force kernel uses (1: the single grid).
    pub fn levels(&self) -> usize {
        self.work.levels.as_ref().map_or(1, |l| l.len())
    }

    /// Largest overlap and overlapping pair ends of the last force pass.
    pub fn overlaps(&self) -> (f64, u64) {
        (self.stats.max_overlap, self.stats.pair_ends)
    }

    /// Force passes so far that reused the candidate lists.
    pub fn passes_with_lists(&self) -> u64 {
        self.work.lists.reused
    }

    /// Rows of cells whose candidate lists overflowed their budget, summed
    /// over the builds so far.
    pub fn rows_over_budget(&self) -> u64 {
        self.work.lists.rows_over
    }

    /// Mean candidate-list length per owned particle at the last build.
    pub fn mean_list_length(&self) -> f64 {
        self.work.lists.mean_length()
    }

    /// Force passes so far that built the candidate lists.
    pub fn list_builds(&self) -> u64 {
        self.work.lists.builds
    }

    /// Words the single grid's list buffer holds (the re-bin's scratch is
    /// kept there only while that grid's lists are in use).
    pub fn list_buffer_words(&self) -> usize {
        self.work.lists.buffer_words()
    }

    /// Re-bins now, as a step that strayed too far would.
    pub fn rebin(&mut self, plan: &Plan, comm: &dyn Comm) {
        migrate::rebin(plan, comm, &mut self.particles, &mut self.work).unwrap();
    }

    /// The centres of the held particles, in store order.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.work.pos
    }

    /// One iteration: a FIRE step, a re-bin if some particle strayed
    /// too far, the forces. Returns the largest overlap.
    pub fn iteration(&mut self, plan: &Plan, comm: &dyn Comm) -> f64 {
        let (p, w, g) = (&mut self.particles, &mut self.work, &self.geo);
        let stepped = self.fire.step(plan, comm, p, w, g, &self.stats);
        w.lists.moved_owned = stepped.listed;
        if stepped.drift > 1.0 {
            migrate::rebin(plan, comm, p, w).unwrap();
        }
        self.stats = forces::forces(plan, p, w, g, self.seed).unwrap();
        self.stats.max_overlap
    }
}
