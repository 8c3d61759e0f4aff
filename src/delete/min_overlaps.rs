//! Algorithm 2 of the seed: with threshold m from the starting value down to
//! 1, visit particles in priority order and delete each whose current count
//! of overlapping neighbours is at least m; counts fall as neighbours go, so
//! a particle's count is taken when it is visited, after every earlier
//! neighbour has been decided.
//!
//! Counts are counted once and then kept exact by decrementing the
//! neighbours of every deleted particle as it is deleted (a deleted ghost's
//! owned neighbours after the round), so a round costs work in proportion
//! to its candidates and deletions, not to all particles.
//!
//! A round whose threshold is the largest count left (every round but a
//! first one started lower by `min_overlaps`: a round at m leaves every
//! count below m) marks only candidates whose count is exactly m, and a
//! marked candidate is then deleted if and only if no earlier marked
//! neighbour is: the round deletes the priority-greedy independent set of
//! the marked candidates. That is decided from states alone, so a candidate
//! is kept as soon as one earlier marked neighbour is deleted (without
//! waiting for the others), and a deleted one decides its later marked
//! neighbours on this rank (kept) without their own search: 1.6 searches
//! per deletion instead of 3.3 on the 1.19e6-candidate scene of the README
//! (1.03 since the rounds decide in priority order, `super::resolve`).
//! They are held in 16 bits when no count can exceed that (the usual case:
//! a count is at most the candidates of 27 cells), else in 32.

use super::neighbourhood::Neighbourhood;
use super::row_scan::prefetch_line;
use super::{load, set_bits, state, Context, Search, Verdict};
use crate::ghost;
use crate::particles::CellRows;
mod counts;

use counts::{mark, round_end, Count};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU16, AtomicU32, Ordering};

/// The figures of one round, for the trace.
#[derive(Debug, Clone, Copy)]
pub struct Round {
    pub threshold: u32,
    pub deleted: u64,
    /// Their volume, in the fixed point of [`crate::measure::volume_fixed`]
    /// (exact: the running packing fraction needs no pass over all).
    pub deleted_volume: u128,
    /// Pairs overlapping beyond the threshold after the round.
    pub overlapping_pairs: u64,
    /// The next round's threshold (0: this was the last round): one less,
    /// or the largest count left when that is lower.
    pub next_threshold: u32,
}

/// The candidate is still present.
#[inline]
fn alive(s: u8) -> bool {
    s & state::DELETED == 0
}

/// The candidate was marked and deleted in the current round.
#[inline]
fn gone(s: u8) -> bool {
    s & (state::CANDIDATE | state::DELETED) == (state::CANDIDATE | state::DELETED)
}

/// Bytes per candidate the counts take.
pub fn count_bytes(ctx: &Context) -> usize {
    if wide_counts(ctx) {
        4
    } else {
        2
    }
}

/// True when some count could exceed 16 bits.
fn wide_counts(ctx: &Context) -> bool {
    let store = ctx.store;
    let most = (0..store.cell_start.len() - 1)
        .into_par_iter()
        .map(|c| store.cell(c).len())
        .max()
        .unwrap_or(0);
    27 * most >= u16::MAX as usize
}

/// Runs algorithm 2 from threshold `start` (None: the largest count present),
/// over the candidates `states` leaves (a resumed run starts from the
/// states after a round: the counts are counted from them).
/// `after_round` sees each round's figures and states as it ends; an error
/// it returns ends the run.
pub fn run(
    ctx: &Context,
    states: &mut [u8],
    start: Option<u32>,
    after_round: impl FnMut(Round, &[u8]) -> crate::Result<()>,
) -> crate::Result<()> {
    if wide_counts(ctx) {
        run_with::<AtomicU32>(ctx, states, start, after_round)
    } else {
        run_with::<AtomicU16>(ctx, states, start, after_round)
    }
}

fn run_with<C: Count>(
    ctx: &Context,
    states: &mut [u8],
    start: Option<u32>,
    mut after_round: impl FnMut(Round, &[u8]) -> crate::Result<()>,
) -> crate::Result<()> {
    let plan = ctx.plan;
    let alone = super::one_thread();
    let owned = ctx.store.owned(plan);
    let snapshot: &[u8] = states;
    let count: Vec<C> = owned.clone().into_par_iter().map(|_| C::zero()).collect();
    let set = |i: usize, n: u32| count[i - owned.start].add(n, alone);
    ctx.conflict_counts(|i| alive(snapshot[i]), set);
    let slot = |i: usize| &count[i - owned.start];
    // The counts a search about to start will lower (a hint).
    let ahead = |i: usize| {
        if owned.contains(&i) {
            prefetch_line(slot(i));
        }
    };
    let top_count = |states: &[u8]| {
        let local = owned
            .clone()
            .into_par_iter()
            .filter(|&i| alive(states[i]))
            .map(|i| slot(i).get())
            .max()
            .unwrap_or(0);
        ctx.comm.max_u64(local as u64) as u32
    };
    let mut top = top_count(states);
    let mut m = start.unwrap_or(u32::MAX).min(top);
    while m >= 1 {
        let (work, marked) = mark(ctx, &count, states, m);
        ghost::refresh_halo(plan, ctx.comm, ctx.store, states);
        let pending = |s: u8| s & (state::CANDIDATE | state::DELETED) == state::CANDIDATE;
        let include = |s: u8| alive(s) || gone(s);
        // Only marked candidates can go this round; a deleted owned one
        // lowers its owned neighbours' counts itself, ghosts' owners only
        // their own (the rest after the round).
        let any_marked = ctx.comm.sum_u64(marked) > 0;
        if any_marked && m == top {
            // Every marked count is m: deleted if and only if no earlier
            // marked neighbour is (see the module's doc). Counts are not
            // read, so their decrements need no ordering.
            ctx.decide_cells(
                work,
                states,
                Search::InPlace,
                pending,
                include,
                |_, id, conflicts, s| {
                    let mine = ctx.priority(id);
                    let mut waits = None;
                    for (j, idj) in conflicts.iter() {
                        let sj = load(s, j);
                        if sj & state::CANDIDATE != 0 && ctx.priority(idj) < mine {
                            if sj & state::DELETED != 0 {
                                return Verdict::Keep;
                            }
                            if sj & state::DECIDED == 0 {
                                waits = Some(j);
                            }
                        }
                    }
                    if let Some(j) = waits {
                        return Verdict::Wait(j);
                    }
                    // Lower its owned neighbours' counts; its undecided marked
                    // ones, all later (an earlier one would have made it wait),
                    // are kept: decided now.
                    for (j, _) in conflicts.iter() {
                        let sj = load(s, j);
                        if owned.contains(&j) && alive(sj) {
                            slot(j).decrement(alone);
                            if sj & (state::CANDIDATE | state::DECIDED) == state::CANDIDATE {
                                set_bits(&s[j], state::DECIDED, alone, Ordering::Relaxed);
                            }
                        }
                    }
                    Verdict::Delete
                },
                ahead,
            );
        } else if any_marked {
            // A first round below the top: a marked candidate is decided
            // only after every earlier marked neighbour, and a later one
            // waits for it, so its count when it is visited is exactly its
            // count then (a neighbour's decrements are released with its
            // state and acquired here). Ghosts deleted this round are
            // subtracted where they are seen, and from the counts after.
            ctx.decide_cells(
                work,
                states,
                Search::InPlace,
                pending,
                include,
                |i, id, conflicts, s| {
                    let mine = ctx.priority(id);
                    let mut ghosts_gone = 0;
                    for (j, idj) in conflicts.iter() {
                        let sj = s[j].load(Ordering::Acquire);
                        if sj & (state::CANDIDATE | state::DECIDED) == state::CANDIDATE {
                            if ctx.priority(idj) < mine {
                                return Verdict::Wait(j);
                            }
                        } else if gone(sj) && !owned.contains(&j) {
                            ghosts_gone += 1;
                        }
                    }
                    let delete = slot(i).get() - ghosts_gone >= m;
                    if delete {
                        for (j, _) in conflicts.iter() {
                            if owned.contains(&j) && alive(load(s, j)) {
                                slot(j).decrement(alone);
                            }
                        }
                    }
                    if delete {
                        Verdict::Delete
                    } else {
                        Verdict::Keep
                    }
                },
                ahead,
            );
        }
        // Every ghost deleted this round lowers the counts of its owned
        // neighbours still present (the halo cells only).
        {
            let snapshot: &[u8] = states;
            let owned_cells = plan.owned_cells();
            let halo = (0..owned_cells.start).chain(owned_cells.end..plan.local_cells());
            let halo: Vec<usize> = halo.collect();
            halo.into_par_iter()
                .with_min_len(64)
                .for_each_init(Neighbourhood::default, |nb, c| {
                    ctx.visit_cell(
                        nb,
                        c,
                        Search::InPlace,
                        |i| gone(snapshot[i]) || alive(snapshot[i]),
                        |i| gone(snapshot[i]),
                        |_, _, conflicts| {
                            for (j, _) in conflicts.iter() {
                                if owned.contains(&j) && alive(snapshot[j]) {
                                    slot(j).decrement(alone);
                                }
                            }
                        },
                    )
                });
        }
        // One pass: deletions of the round, remaining pairs (each counted
        // by both of its candidates' owners), the next threshold; flags cleared.
        let (deleted, volume, counted, top_left) =
            round_end(ctx, &count, &mut states[owned.clone()]);
        let (below, rest) = states.split_at_mut(owned.start);
        for s in below.iter_mut().chain(&mut rest[owned.len()..]) {
            *s &= !(state::CANDIDATE | state::DECIDED);
        }
        top = ctx.comm.max_u64(top_left as u64) as u32;
        let round = Round {
            threshold: m,
            deleted: ctx.comm.sum_u64(deleted),
            deleted_volume: ctx.comm.sum_u128(volume),
            overlapping_pairs: ctx.comm.sum_u64(counted) / 2,
            // Skip thresholds no candidate reaches.
            next_threshold: (m - 1).min(top),
        };
        after_round(round, states)?;
        m = round.next_threshold;
    }
    Ok(())
}
