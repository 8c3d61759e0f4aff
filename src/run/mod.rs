//! The pipeline driver: plan, insert, delete, (reduce to target), measure,
//! write — running only the stages the scene needs — and the summary a user
//! reads at the end. Progress and summary come from rank 0 alone. The
//! relaxation pipeline, with its checkpoints and `--resume`, is in
//! `relaxation.rs`; the size checks before allocating in `size.rs`.

use crate::comm::Comm;
use crate::delete::{state, to_target};
use crate::error::{Error, Result};
use crate::ghost;
use crate::grid::CellGrid;
use crate::insert::InsertParams;
use crate::measure::{self, Stats};
use crate::particles::{CellRows, Particles, Radii};
use crate::plan::Plan;
use crate::psd::passing::{passing_text, summary_passing, Passing};
use crate::scene::{Algorithm, Scene};
use crate::trace::{RunTrace, StageClock};
use crate::write::{self, CheckpointKind, FileAttributes, LocalParticles, RadiusColumn};

mod deletion;
mod relaxation;
mod size;
use deletion::{resume_deletion, run_deletion_pipeline};
use relaxation::{resume_relaxation, run_relaxation};
pub use size::*;

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Figures of the packing written.
    pub stats: Stats,
    /// Candidates inserted.
    pub candidates: u64,
    /// The stages that ran, in order, with their traces.
    pub trace: RunTrace,
    /// True when a target was given and reached.
    pub target_reached: Option<bool>,
    /// d10, d50, d90 by mass and by number of the written spheres (None if
    /// all are equal).
    pub passing: Option<Passing>,
    /// The settled bed (`--gravity`).
    pub bed: Option<crate::bed::Bed>,
    /// The largest peak resident memory of any rank, in bytes, at the end
    /// of the write (None where the system does not tell).
    pub peak_memory: Option<u64>,
}

/// Prints progress on rank 0 unless quiet, with a bar below the lines when
/// stderr is a terminal (`crate::progress::StageBar`).
pub struct Progress {
    enabled: bool,
    bar: crate::progress::StageBar,
}

impl Progress {
    pub fn new(comm: &dyn Comm, quiet: bool) -> Self {
        Progress {
            enabled: comm.rank() == 0 && !quiet,
            bar: crate::progress::StageBar::new(crate::progress::visible(comm.rank(), quiet)),
        }
    }
    pub fn say(&self, text: impl FnOnce() -> String) {
        if self.enabled {
            self.bar.line(&text());
        }
    }
    /// The bar's stage (nothing is printed).
    fn stage(&self, name: &str) {
        self.bar.stage(name);
    }
}

/// Runs `scene` on the ranks of `comm` and writes its output. A scene that
/// names no algorithm and whose target deletion cannot reach is relaxed.
pub fn run(scene: &Scene, comm: &dyn Comm) -> Result<Summary> {
    check_memory_variable()?;
    let progress = Progress::new(comm, scene.options.quiet);
    let relaxed = || Scene {
        algorithm: Algorithm::Relax,
        ..scene.clone()
    };
    // A deletion short of the target goes on to relaxation when allowed.
    let or_relax = |run: Result<Summary>, may_relax: bool| match run {
        Err(Error::TargetNotReached { message, .. }) if may_relax => {
            progress.say(|| format!("{message}: switching to relaxation"));
            run_relaxation(&relaxed(), comm, &progress)
        }
        other => other,
    };
    if scene.options.resume {
        let path = scene
            .resume_from()
            .expect("a resumed run has a checkpoint to read");
        let deletion = write::checkpoint_kind(path) == Some(CheckpointKind::Deletion);
        // A scene that may relax resumes its relaxation unless the
        // checkpoint is its deletion's; another resumes its deletion (and
        // is told what is wrong with a checkpoint that is not one).
        let may_relax = !scene.algorithm_given && scene.target_fraction.is_some();
        return if comm.any(deletion) || !(scene.algorithm == Algorithm::Relax || may_relax) {
            let (run, may_relax) = resume_deletion(scene, comm, &progress);
            or_relax(run, may_relax)
        } else if scene.algorithm == Algorithm::Relax {
            resume_relaxation(scene, comm, &progress)
        } else {
            resume_relaxation(&relaxed(), comm, &progress)
        };
    }
    if scene.algorithm == Algorithm::Relax {
        return run_relaxation(scene, comm, &progress);
    }
    or_relax(
        run_deletion_pipeline(scene, comm, &progress),
        !scene.algorithm_given,
    )
}

/// What a run of `scene` checkpoints (None: no checkpoints), after the
/// stages in `trace`, `candidates` inserted.
fn checkpointing(
    scene: &Scene,
    trace: &RunTrace,
    candidates: u64,
) -> Option<crate::checkpoint::Checkpointing> {
    (scene.checkpoint_every > 0.0).then(|| crate::checkpoint::Checkpointing {
        every: scene.checkpoint_every,
        path: scene.checkpoint.clone(),
        scene: scene.to_toml(),
        prior: trace.clone(),
        candidates,
        hints: scene.mpiio_hint.clone(),
    })
}

/// Removes the checkpoint written and the one resumed from, once the
/// packing is written: they have done their work.
fn remove_checkpoints(scene: &Scene, comm: &dyn Comm) {
    if comm.rank() == 0 {
        if scene.checkpoint_every > 0.0 || scene.options.resume {
            let _ = std::fs::remove_file(&scene.checkpoint);
        }
        if let Some(read) = scene.resume_from() {
            let _ = std::fs::remove_file(read);
        }
    }
}

/// The plan, and the candidates `draw` inserts into it (the first stage):
/// the compact candidate store for deletion, the full store for relaxation.
#[allow(clippy::too_many_arguments)]
fn plan_and_insert<S: CellRows>(
    scene: &Scene,
    comm: &dyn Comm,
    progress: &Progress,
    cell_diameter: f64,
    insertion_fraction: f64,
    bytes_per_candidate: &[f64],
    trace: &mut RunTrace,
    draw: impl FnOnce(&Plan, &InsertParams) -> Result<S>,
) -> Result<(Plan, S, u64)> {
    let grid = CellGrid::new(scene.origin, scene.box_len, scene.periodic, cell_diameter);
    let params = InsertParams {
        seed: scene.seed,
        sizes: &scene.sizes,
        insertion_fraction,
    };
    check_size(&grid, &params, bytes_per_candidate, comm)?;
    let plan = Plan::new(grid, comm.rank(), comm.size())?;
    progress.say(|| {
        let g = &plan.grid;
        format!(
            "packgen {}: {} x {} x {} cells of {:.4} on {} rank(s), {} thread(s) each",
            env!("CARGO_PKG_VERSION"),
            g.n[0],
            g.n[1],
            g.n[2],
            g.h[plan.grid.slab_axis()],
            comm.size(),
            rayon::current_num_threads()
        )
    });
    progress.stage("insert");
    crate::fault::at_stage(comm, "insert")?;
    let mut clock = StageClock::start("insert");
    let particles = draw(&plan, &params)?;
    let inserted = measure::measure_fraction(&plan, &particles, comm, |_| true);
    clock.row_partial(inserted.0, inserted.1, None, None, inserted.0);
    progress.say(|| {
        format!(
            "insert: {} candidates, insertion fraction {:.4}, {:.2} s",
            inserted.0,
            inserted.1,
            clock.elapsed()
        )
    });
    clock.finish(trace);
    Ok((plan, particles, inserted.0))
}

/// measure -> write -> summary.
#[allow(clippy::too_many_arguments)]
fn finish(
    scene: &Scene,
    plan: &Plan,
    particles: &Particles,
    comm: &dyn Comm,
    mut trace: RunTrace,
    candidates: u64,
    target_reached: Option<bool>,
    progress: &Progress,
) -> Result<Summary> {
    progress.stage("measure and write");
    crate::fault::at_stage(comm, "measure and write")?;
    let mut clock = StageClock::start("measure");
    let stats = measure::measure(plan, particles, comm, |_| true);
    clock.row(
        stats.particles,
        stats.packing_fraction,
        stats.overlapping_pairs,
        stats.max_overlap,
        0,
    );
    clock.finish(&mut trace);

    let passing = match &particles.radius {
        Radii::Uniform(_) => None,
        Radii::PerParticle(v) => summary_passing(&v[particles.owned(plan)], comm),
    };
    let bed = scene
        .gravity
        .map(|axis| crate::bed::measure(plan, particles, comm, axis));
    let clock = StageClock::start("write");
    let figures = (passing, bed.clone());
    let hints = write_output(scene, plan, particles, comm, &stats, figures, &trace)?;
    clock.finish(&mut trace);
    if let Some(line) = hints.note() {
        progress.say(|| line);
    }

    // Every rank's peak, for the user sizing the next run: the largest.
    let peak = comm.max_u64(peak_resident_memory().unwrap_or(0));
    let summary = Summary {
        stats,
        candidates,
        trace,
        target_reached,
        passing,
        bed,
        peak_memory: (peak > 0).then_some(peak),
    };
    progress.say(|| summary_text(scene, &summary));
    Ok(summary)
}

/// Drops the particles marked deleted (halo copies too: their states are fresh).
fn compact(particles: &mut Particles, states: &[u8]) {
    let keep: Vec<bool> = states.iter().map(|s| s & state::DELETED == 0).collect();
    particles.retain(&keep);
}

/// Deletes random particles down to `target`; Ok(false) when the packing is
/// already below it and `--best-effort` allows going on.
#[allow(clippy::too_many_arguments)]
fn reduce_to_target(
    scene: &Scene,
    target: f64,
    side: to_target::Side,
    plan: &Plan,
    particles: &mut Particles,
    comm: &dyn Comm,
    trace: &mut RunTrace,
    progress: &Progress,
) -> Result<bool> {
    let now = measure::measure_fraction(plan, particles, comm, |_| true);
    if now.1 + 1e-12 < target {
        let message = format!(
            "the packing reached {:.4}; algorithm {} cannot reach {target} (try a lower target, another insertion fraction, --refill, or --best-effort to keep the {:.4} packing)",
            now.1,
            scene.algorithm.name(),
            now.1
        );
        if !scene.best_effort {
            return Err(Error::TargetNotReached { target, message });
        }
        progress.say(|| format!("warning: target {target} not reached; {message}"));
        return Ok(false);
    }
    progress.stage("to_target");
    crate::fault::at_stage(comm, "to_target")?;
    let mut clock = StageClock::start("to_target");
    let mut states = vec![0u8; particles.len()];
    let deleted = to_target::run(
        plan,
        particles,
        comm,
        &mut states,
        scene.seed,
        measure::fixed_of(target),
        side,
    );
    ghost::refresh_halo(plan, comm, particles, &mut states);
    compact(particles, &states);
    let after = measure::measure_fraction(plan, particles, comm, |_| true);
    clock.row_partial(after.0, after.1, None, None, deleted);
    progress.say(|| {
        format!(
            "to_target: deleted {deleted} at random, packing fraction {:.4}",
            after.1
        )
    });
    clock.finish(trace);
    Ok(true)
}

fn write_output(
    scene: &Scene,
    plan: &Plan,
    particles: &Particles,
    comm: &dyn Comm,
    stats: &Stats,
    (passing, bed): (Option<Passing>, Option<crate::bed::Bed>),
    trace: &RunTrace,
) -> Result<write::AppliedHints> {
    let owned = particles.owned(plan);
    let radius = match &particles.radius {
        Radii::Uniform(r) => RadiusColumn::Uniform(*r),
        Radii::PerParticle(v) => RadiusColumn::PerParticle(&v[owned.clone()]),
    };
    let local = LocalParticles {
        position: &particles.position[owned.clone()],
        radius,
        id: &particles.id[owned],
    };
    let hi = [0, 1, 2].map(|a| scene.origin[a] + scene.box_len[a]);
    let stages: Vec<&str> = trace.stages.iter().map(|s| s.name.as_str()).collect();
    let attrs = FileAttributes {
        box_lo: scene.origin,
        box_hi: hi,
        periodic: scene.periodic.map(|p| p as u8),
        seed: scene.seed,
        algorithm: scene.algorithm.name().to_string(),
        packing_fraction: stats.packing_fraction,
        target_fraction: scene.target_fraction,
        n_particles: stats.particles,
        n_ranks: comm.size() as u64,
        packgen_version: env!("CARGO_PKG_VERSION").to_string(),
        scene: scene.to_toml(),
        max_overlap: stats.max_overlap,
        overlapping_pairs: stats.overlapping_pairs,
        stages_run: stages.join(","),
        passing,
        bed: bed.map(|b| [b.bulk.unwrap_or(f64::NAN), b.surface, b.height]),
    };
    write::write_packing(
        &scene.output,
        comm,
        &local,
        &attrs,
        trace,
        &scene.mpiio_hint,
    )
}

/// The end-of-run summary.
/// The summary lines of a settled bed.
fn bed_text(b: &crate::bed::Bed) -> String {
    let axis = ["x", "y", "z"][b.axis];
    let bulk = match b.bulk {
        Some(f) => format!(
            "{f:.4} (slabs {} to {} of {:.4} from the floor)",
            b.bulk_slabs.start + 1,
            b.bulk_slabs.end,
            b.slab
        ),
        None => "none (the bed is too shallow)".into(),
    };
    format!(
        "  bed (gravity {axis})    bulk fraction {bulk}
  free surface       {axis} = {:.4} (the slab fraction falls to half its peak)
  bed height         {:.4} (the spheres' volume at the bulk fraction)
",
        b.surface, b.height
    )
}

pub fn summary_text(scene: &Scene, s: &Summary) -> String {
    let mut out = String::new();
    out += "summary\n";
    out += &format!("  particles          {}\n", s.stats.particles);
    out += &format!("  packing fraction   {:.6}\n", s.stats.packing_fraction);
    if let Some(t) = scene.target_fraction {
        out += &format!(
            "  target fraction    {t} ({})\n",
            if s.target_reached == Some(true) {
                "reached"
            } else {
                "NOT reached"
            }
        );
    }
    out += &format!("  overlapping pairs  {}\n", s.stats.overlapping_pairs);
    out += &format!(
        "  max overlap        {:.3e} of the smaller radius\n",
        s.stats.max_overlap
    );
    if let Some(p) = &s.passing {
        out += &passing_text(p, "  ");
    }
    if let Some(b) = &s.bed {
        out += &bed_text(b);
    }
    out += &format!("  candidates         {}\n", s.candidates);
    out += "  stage times (s)   ";
    for st in &s.trace.stages {
        out += &format!(" {} {:.3}", st.name, st.seconds);
    }
    if let Some(bytes) = s.peak_memory {
        out += &format!(
            "\n  peak memory        {:.1} MiB on the fullest rank (resident)",
            bytes as f64 / 1048576.0
        );
    }
    out += &format!("\n  output             {}\n", scene.output.display());
    out
}
