//! The deletion pipeline: insert the candidates, delete (algorithm 1, 2
//! or priority, writing checkpoints between rounds when asked), refill,
//! cut to the target at random; or pick a killed deletion up from its
//! checkpoint (`--resume`, `packgen resume`), drawing the candidates
//! again. Then measure and write, and remove the checkpoints once the
//! packing is written.

use super::{checkpointing, remove_checkpoints, Progress, Summary};
use super::{deletion_bytes_choices, finish, plan_and_insert, reduce_to_target};
use crate::candidates::{self, Candidates};
use crate::checkpoint::{Checkpointing, Due};
use crate::comm::Comm;
use crate::delete::checkpoint::{self as deletion_checkpoint, At};
use crate::delete::{greedy, min_overlaps, priority, state, to_target, Context};
use crate::error::Result;
use crate::ghost;
use crate::measure;
use crate::plan::Plan;
use crate::refill;
use crate::scene::{Algorithm, Scene};
use crate::trace::{RunTrace, StageClock};

/// insert -> delete -> (refill) -> (random deletion to the target).
pub(super) fn run_deletion_pipeline(
    scene: &Scene,
    comm: &dyn Comm,
    progress: &Progress,
) -> Result<Summary> {
    let mut trace = RunTrace::default();
    let (plan, store, candidates) = insert(scene, comm, progress, &mut trace)?;
    let states = crate::error::try_filled(store.len(), 0u8, "the deletion states")?;
    crate::fault::at_stage(comm, "delete")?;
    progress.stage("delete");
    let clock = StageClock::start("delete");
    let run = (&plan, store, states, comm, trace, candidates);
    delete_and_finish(scene, run, clock, None, progress)
}

/// The candidates of `scene`, drawn into its plan (the first stage).
fn insert(
    scene: &Scene,
    comm: &dyn Comm,
    progress: &Progress,
    trace: &mut RunTrace,
) -> Result<(Plan, Candidates, u64)> {
    plan_and_insert(
        scene,
        comm,
        progress,
        2.0 * scene.sizes.r_max(),
        scene.insertion_fraction,
        &deletion_bytes_choices(scene),
        trace,
        candidates::insert,
    )
}

/// The candidates drawn again -> the states of the checkpoint -> delete
/// from the round after it (`--resume`, `packgen resume` of a deletion's
/// checkpoint). Err(TargetNotReached) tells the caller whether the run may
/// go on to relaxation (the second value).
pub(super) fn resume_deletion(
    scene: &Scene,
    comm: &dyn Comm,
    progress: &Progress,
) -> (Result<Summary>, bool) {
    let mut may_relax = false;
    let run = (|| {
        let path = scene
            .resume_from()
            .expect("a resumed run has a checkpoint to read");
        // The checkpoint's scene is checked before the candidates are drawn.
        let recorded = crate::checkpoint::read_scene(path, comm)?;
        crate::checkpoint::check_scene(&recorded, &scene.to_toml(), path)?;
        // The insertion's trace is the checkpoint's.
        let (plan, store, candidates) = insert(scene, comm, progress, &mut RunTrace::default())?;
        let mut states = crate::error::try_filled(store.len(), 0u8, "the deletion states")?;
        let resumed =
            deletion_checkpoint::read(&plan, &store, comm, path, &scene.to_toml(), &mut states)?;
        may_relax = resumed.at.may_relax;
        ghost::refresh_halo(&plan, comm, &store, &mut states);
        progress.say(|| {
            format!(
                "delete: resuming from {} after round {}",
                path.display(),
                resumed.at.rounds
            )
        });
        progress.stage("delete");
        crate::fault::at_stage(comm, "delete")?;
        let clock = StageClock::resumed(resumed.delete);
        let run = (&plan, store, states, comm, resumed.prior, candidates);
        delete_and_finish(scene, run, clock, Some(resumed.at), progress)
    })();
    (run, may_relax)
}

/// A run's state once its candidates are drawn: the plan, the candidates,
/// their states, the ranks, the trace of the stages so far and the number
/// of candidates.
type Drawn<'a> = (&'a Plan, Candidates, Vec<u8>, &'a dyn Comm, RunTrace, u64);

/// delete (from `from`, None: the start; the deletion's rows so far in
/// `clock`) -> survivors -> (refill) -> (random deletion to the target) ->
/// measure and write; the checkpoints go once the packing is written.
fn delete_and_finish(
    scene: &Scene,
    (plan, store, mut states, comm, mut trace, candidates): Drawn,
    clock: StageClock,
    from: Option<At>,
    progress: &Progress,
) -> Result<Summary> {
    let deletion = Deletion {
        scene,
        plan,
        store: &store,
        comm,
        progress,
        checkpointing: checkpointing(scene, &trace, candidates),
        candidates,
    };
    deletion.run(&mut states, clock, from, &mut trace)?;
    drop(deletion);
    let mut particles = store.into_survivors(plan, states, |s| s & state::DELETED == 0)?;

    if scene.refill > 0 {
        progress.stage("refill");
        crate::fault::at_stage(comm, "refill")?;
        let mut clock = StageClock::start("refill");
        let added = refill::refill(
            plan,
            comm,
            &mut particles,
            &scene.sizes,
            scene.seed,
            scene.refill,
        )?;
        let st = measure::measure_fraction(plan, &particles, comm, |_| true);
        clock.row_partial(st.0, st.1, None, None, added);
        progress.say(|| {
            format!(
                "refill: added {added}, {} particles, packing fraction {:.4}, {:.2} s",
                st.0,
                st.1,
                clock.elapsed()
            )
        });
        clock.finish(&mut trace);
    }

    let target_reached = match scene.target_fraction {
        Some(target) => Some(reduce_to_target(
            scene,
            target,
            to_target::Side::AtMost,
            plan,
            &mut particles,
            comm,
            &mut trace,
            progress,
        )?),
        None => None,
    };
    let summary = finish(
        scene,
        plan,
        &particles,
        comm,
        trace,
        candidates,
        target_reached,
        progress,
    )?;
    remove_checkpoints(scene, comm);
    Ok(summary)
}

/// One deletion stage: the candidates, where it reports, and what it
/// checkpoints.
struct Deletion<'a> {
    scene: &'a Scene,
    plan: &'a Plan,
    store: &'a Candidates,
    comm: &'a dyn Comm,
    progress: &'a Progress,
    checkpointing: Option<Checkpointing>,
    /// Candidates inserted, over all ranks.
    candidates: u64,
}

impl Deletion<'_> {
    /// Runs the scene's algorithm from `from` (None: the start) over
    /// `states`, the rows of `clock`, and files its trace in `trace`.
    fn run(
        &self,
        states: &mut [u8],
        mut clock: StageClock,
        from: Option<At>,
        trace: &mut RunTrace,
    ) -> Result<()> {
        let (scene, plan, store, comm, progress) =
            (self.scene, self.plan, self.store, self.comm, self.progress);
        // The level search where it fits beside the store; else the single
        // grid, which finds the same conflicts more slowly. (One radius
        // never searches on levels: nothing to check.)
        let search = crate::delete::levels::bytes_per_candidate(crate::delete::levels::most_rows(
            store,
        ) as f64);
        let levels_fit = store.radius.uniform().is_some()
            || super::size::extra_fits(store.len() as f64 * search, comm);
        let least = crate::delete::levels::least_gain(scene.algorithm);
        let ctx = if levels_fit {
            Context::new(
                plan,
                store,
                comm,
                scene.overlap_threshold,
                scene.seed,
                least,
            )?
        } else {
            Context::single(plan, store, comm, scene.overlap_threshold, scene.seed)
        };
        if !levels_fit && crate::delete::levels::choose(plan, comm, store, least).len() > 1 {
            progress.say(|| {
                "delete: conflict search on the single grid (the level search does not fit in memory)".to_string()
            });
        }
        if let Some(search) = ctx.level_search() {
            let n = search.levels().len();
            progress.say(|| format!("delete: conflict search on {n} levels of cells"));
        }
        let mut due = Due::new(scene.checkpoint_every);
        let fault_armed = std::env::var_os(crate::fault::VARIABLE).is_some();
        // After each round: a checkpoint when due (none after the last: the
        // stage ends there), then an injected fault when asked for
        // (`PACKGEN_FAIL_AT=RANK:delete-round-K`).
        let mut after = |at: At, last: bool, s: &[u8], clock: &StageClock| -> Result<()> {
            if let Some(c) = &self.checkpointing {
                if !last && due.due(comm) {
                    let start = std::time::Instant::now();
                    deletion_checkpoint::write(plan, store, comm, s, c, clock.snapshot(), &at)?;
                    due.restart();
                    progress.say(|| {
                        format!(
                            "delete: checkpoint after round {} in {} ({:.2} s)",
                            at.rounds,
                            c.path.display(),
                            start.elapsed().as_secs_f64()
                        )
                    });
                }
            }
            if fault_armed {
                crate::fault::at_stage(comm, &format!("delete-round-{}", at.rounds))?;
            }
            Ok(())
        };
        let at = |rounds: u64, next: u64, exchanges: u64| At {
            rounds,
            next,
            exchanges,
            candidates: self.candidates,
            may_relax: !scene.algorithm_given,
        };
        let alive = |s: &[u8], i: usize| s[i] & state::DELETED == 0;
        match scene.algorithm {
            Algorithm::Greedy => {
                let (band, exchanges) = from.map_or((0, 0), |f| (f.next as u8, f.exchanges));
                let bands = u64::from(greedy::band_count(&ctx));
                let rounds = greedy::run_from(&ctx, states, band, exchanges, |b, exchanges, s| {
                    let b = u64::from(b) + 1;
                    // A line per band: at 10^8 a band takes minutes.
                    progress.say(|| format!("delete (algorithm 1): band {b} of {bands} decided, {exchanges} exchange round(s)"));
                    after(at(b, b, exchanges), b == bands, s, &clock)
                })?;
                let st = measure::measure_fraction(plan, store, comm, |i| alive(states, i));
                clock.row_partial(st.0, st.1, None, None, rounds);
                progress.say(|| format!("delete (algorithm 1): {} particles, packing fraction {:.4}, {rounds} exchange round(s)", st.0, st.1));
            }
            Algorithm::MinOverlaps => {
                // The running count and volume, exact: the same figures as a
                // pass over every candidate after each round.
                let mut left = measure::measure_fixed(plan, store, comm, |i| alive(states, i));
                let mut done = from.map_or(0, |f| f.rounds);
                let start = from.map_or(scene.min_overlaps, |f| Some(f.next as u32));
                min_overlaps::run(&ctx, states, start, |round, s| {
                    left = (left.0 - round.deleted, left.1 - round.deleted_volume);
                    let st = (left.0, measure::fraction_of(left.1));
                    clock.row_partial(
                        st.0,
                        st.1,
                        Some(round.overlapping_pairs),
                        None,
                        round.deleted,
                    );
                    progress.say(|| {
                        format!("delete (algorithm 2): m = {:>3}: deleted {:>10}, {} left, packing fraction {:.4}", round.threshold, round.deleted, st.0, st.1)
                    });
                    done += 1;
                    let next = u64::from(round.next_threshold);
                    after(at(done, next, 0), next == 0, s, &clock)
                })?;
            }
            Algorithm::Relax => unreachable!("relaxation runs its own pipeline"),
            Algorithm::Priority => {
                let each = |round: u64, deleted: u64, s: &[u8], clock: &mut StageClock| {
                    let st = measure::measure_fraction(plan, store, comm, |i| alive(s, i));
                    clock.row_partial(st.0, st.1, None, None, deleted);
                    progress.say(|| format!("delete (priority): round {round:>3}: deleted {deleted:>10}, {} undecided or kept, packing fraction {:.4}", st.0, st.1));
                };
                let mut round_end = |round: u64, deleted: u64, last: bool, s: &[u8]| {
                    each(round, deleted, s, &mut clock);
                    after(at(round, round, 0), last, s, &clock)
                };
                match from {
                    None => priority::run(&ctx, states, &mut round_end)?,
                    Some(f) => priority::resume(&ctx, states, f.next, &mut round_end)?,
                }
            }
        }
        clock.finish(trace);
        Ok(())
    }
}
