//! The relaxation pipeline: insert the spheres a target needs, cut them to
//! it at random, relax (writing checkpoints when asked), or pick a killed
//! relaxation up from its checkpoint (`--resume`, `packgen resume`); then
//! measure and write, and remove the checkpoints once the packing is
//! written.

use super::{check_relax_size, relax_cell_diameter, relax_draw, relax_insert};
use super::{checkpointing, finish, plan_and_insert, reduce_to_target, remove_checkpoints};
use super::{Progress, Summary};
use crate::comm::Comm;
use crate::delete::to_target;
use crate::error::{Error, Result};
use crate::grid::CellGrid;
use crate::particles::Particles;
use crate::plan::Plan;
use crate::relax;
use crate::scene::Scene;
use crate::trace::{RunTrace, StageClock};

/// insert (as many spheres as the target needs) -> random deletion to just
/// above the target -> relax until the overlaps are below the tolerance.
pub(super) fn run_relaxation(
    scene: &Scene,
    comm: &dyn Comm,
    progress: &Progress,
) -> Result<Summary> {
    let target = scene
        .target_fraction
        .expect("relaxation has a target (checked by the scene)");
    let mut trace = RunTrace::default();
    let (expected, fraction) = relax_draw(scene, target);
    let lists = check_relax_size(scene, expected * fraction / target, comm)?;
    say_lists(lists, progress);
    let cell_diameter = relax_cell_diameter(scene);
    let (plan, mut particles, candidates) = plan_and_insert(
        scene,
        comm,
        progress,
        cell_diameter,
        fraction,
        &[relax::bytes_per_sphere_of(&scene.sizes, lists)],
        &mut trace,
        |plan, params| {
            relax_insert(scene, target, plan, params, comm, |line| {
                progress.say(|| line)
            })
            .map(|(particles, _)| particles)
        },
    )?;
    reduce_to_target(
        scene,
        target,
        to_target::Side::AtLeast,
        &plan,
        &mut particles,
        comm,
        &mut trace,
        progress,
    )?;

    progress.stage("relax");
    crate::fault::at_stage(comm, "relax")?;
    let mut clock = StageClock::start("relax");
    let checkpointing = checkpointing(scene, &trace, candidates);
    let outcome = relax::relax_with(
        &plan,
        comm,
        &mut particles,
        &relax_params(scene, lists),
        &mut clock,
        |line| progress.say(|| line.to_string()),
        checkpointing.as_ref(),
    )?;
    end_relaxation(
        scene,
        &plan,
        particles,
        comm,
        (trace, clock),
        outcome,
        candidates,
        progress,
    )
}

/// The relaxation's parameters in `scene`.
fn relax_params(scene: &Scene, lists: bool) -> relax::RelaxParams {
    relax::RelaxParams {
        tolerance: scene.overlap_tolerance,
        max_iterations: scene.max_iterations,
        seed: scene.seed,
        growth_steps: scene.growth_steps,
        gravity: scene.gravity,
        lists,
    }
}

/// Says that the candidate lists are off (`lists` false: the spheres fit
/// in memory only without them).
fn say_lists(lists: bool, progress: &Progress) {
    if !lists {
        progress.say(|| {
            "relax: candidate lists off (with them the spheres would not fit in memory): \
             every force pass finds the candidates again, the same particles, more slowly"
                .to_string()
        });
    }
}

/// The plan of a relaxation -> the checkpoint read for this rank count ->
/// relax from where it stopped (`--resume`, `packgen resume`).
pub(super) fn resume_relaxation(
    scene: &Scene,
    comm: &dyn Comm,
    progress: &Progress,
) -> Result<Summary> {
    let grid = CellGrid::new(
        scene.origin,
        scene.box_len,
        scene.periodic,
        relax_cell_diameter(scene),
    );
    let plan = Plan::new(grid, comm.rank(), comm.size())?;
    let uniform = scene.sizes.is_mono().then(|| scene.sizes.r_max());
    let path = scene
        .resume_from()
        .expect("a resumed run has a checkpoint to read");
    let resumed = relax::checkpoint::read(&plan, comm, path, &scene.to_toml(), uniform)?;
    let lists = check_relax_size(scene, resumed.n_global as f64, comm)?;
    progress.say(|| {
        format!(
            "packgen {}: resuming the relaxation of {} spheres from {} (iteration {}) on {} rank(s), {} thread(s) each",
            env!("CARGO_PKG_VERSION"),
            resumed.n_global,
            path.display(),
            resumed.iteration,
            comm.size(),
            rayon::current_num_threads()
        )
    });
    say_lists(lists, progress);
    progress.stage("relax");
    crate::fault::at_stage(comm, "relax")?;
    let trace = resumed.prior.clone();
    let candidates = resumed.candidates;
    let mut clock = StageClock::resumed(resumed.relax.clone());
    let checkpointing = checkpointing(scene, &trace, candidates);
    let mut particles = Particles::empty(0, uniform);
    let outcome = relax::resume(
        &plan,
        comm,
        &mut particles,
        resumed,
        &relax_params(scene, lists),
        &mut clock,
        |line| progress.say(|| line.to_string()),
        checkpointing.as_ref(),
    )?;
    end_relaxation(
        scene,
        &plan,
        particles,
        comm,
        (trace, clock),
        outcome,
        candidates,
        progress,
    )
}

/// The end of a relaxation: a failure, or the (best-effort) packing
/// measured and written; then the checkpoint, if any, is removed.
#[allow(clippy::too_many_arguments)]
fn end_relaxation(
    scene: &Scene,
    plan: &Plan,
    mut particles: Particles,
    comm: &dyn Comm,
    (mut trace, clock): (RunTrace, StageClock),
    outcome: relax::RelaxOutcome,
    candidates: u64,
    progress: &Progress,
) -> Result<Summary> {
    let target = scene
        .target_fraction
        .expect("relaxation has a target (checked by the scene)");
    clock.finish(&mut trace);
    if !outcome.converged {
        let message = outcome.failure(scene.overlap_tolerance);
        if !scene.best_effort {
            return Err(Error::TargetNotReached { target, message });
        }
        progress.say(|| format!("warning: {message}; writing the overlap-free packing"));
        relax::shrink(&mut particles, outcome.overlap_free_scale);
    }
    let summary = finish(
        scene,
        plan,
        &particles,
        comm,
        trace,
        candidates,
        Some(outcome.converged),
        progress,
    )?;
    remove_checkpoints(scene, comm);
    Ok(summary)
}
