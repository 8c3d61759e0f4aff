//! Least-overlapped-first deletion (`--algorithm priority`): a minimum-degree
//! greedy independent set, run in synchronous rounds so that it is
//! deterministic and distributes. Each round every undecided particle counts
//! its undecided conflicting neighbours (its degree); a particle whose
//! (degree, priority) is smaller than that of every undecided neighbour is
//! kept, and the neighbours of kept particles are deleted.

use super::neighbourhood::Neighbourhood;
use super::{state, Context, Search};
use crate::ghost;
use crate::particles::CellRows;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};

fn undecided(s: u8) -> bool {
    s & state::DECIDED == 0
}

/// Runs the rounds; `after_round(round, deleted this round, last, states)`
/// sees each round's end, `last` when no candidate is left undecided (an
/// error it returns ends the run).
pub fn run(
    ctx: &Context,
    states: &mut [u8],
    after_round: impl FnMut(u64, u64, bool, &[u8]) -> crate::Result<()>,
) -> crate::Result<()> {
    // Particles already deleted are decided; the rest start undecided.
    for s in states.iter_mut() {
        if *s & state::DELETED != 0 {
            *s |= state::DECIDED;
        } else {
            *s &= !state::DECIDED;
        }
    }
    resume(ctx, states, 0, after_round)
}

/// Runs the rounds after round `done`, from the states it left (`DECIDED`
/// on the kept and the deleted, `DELETED` on the deleted): a round depends
/// on nothing else.
pub fn resume(
    ctx: &Context,
    states: &mut [u8],
    done: u64,
    mut after_round: impl FnMut(u64, u64, bool, &[u8]) -> crate::Result<()>,
) -> crate::Result<()> {
    let n = ctx.store.len();
    let mut degree = vec![0u32; n];
    let mut work = ctx.owned_where(|i| undecided(states[i]));
    let owned = ctx.store.owned(ctx.plan);
    // Each round's counts, written in parallel (a row's by its cell's
    // thread), then copied to `degree` for the halo refresh. A decided
    // row keeps its last count: no least test reads it again.
    let counted: Vec<AtomicU32> = owned.clone().map(|_| AtomicU32::new(0)).collect();
    let mut round = done;
    loop {
        round += 1;
        // Counted afresh each round: cheaper than lowering the degrees
        // from each deleted particle's own search.
        let snapshot: &[u8] = states;
        let set = |i: usize, n: u32| counted[i - owned.start].store(n, Ordering::Relaxed);
        ctx.conflict_counts(|i| undecided(snapshot[i]), set);
        for (d, c) in degree[owned.clone()].iter_mut().zip(&counted) {
            *d = c.load(Ordering::Relaxed);
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.store, &mut degree);
        let degree_now: &[u32] = &degree;
        // Not least once one undecided neighbour is not greater: the search stops
        // there (most particles meet one within their first few conflicts).
        let beaten: Vec<bool> = ctx.any_conflict(
            &work,
            |j| undecided(snapshot[j]),
            |i, id, j, idj| (degree_now[j], ctx.priority(idj)) <= (degree_now[i], ctx.priority(id)),
        );
        let chosen: Vec<u32> = work
            .iter()
            .zip(beaten)
            .filter_map(|(&i, beaten)| (!beaten).then_some(i))
            .collect();
        // The kept of this round (flagged CANDIDATE) delete their undecided
        // neighbours: searched from the kept, owned and ghosts, rather than
        // from every undecided particle (a kept one of an earlier round has
        // no undecided neighbour left).
        for &i in &chosen {
            states[i as usize] |= state::DECIDED | state::CANDIDATE;
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.store, states);
        let fresh = |s: u8| s & (state::CANDIDATE | state::DELETED) == state::CANDIDATE;
        let reached = undecided_near(ctx, states, &owned, fresh);
        let mut doomed = 0u64;
        for &i in &reached {
            let s = &mut states[i as usize];
            doomed += undecided(*s) as u64;
            *s |= state::DECIDED | state::DELETED;
        }
        // Flags off where they were set; the ghosts' come with the refresh.
        for &i in &chosen {
            states[i as usize] &= !state::CANDIDATE;
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.store, states);
        work.retain(|&i| undecided(states[i as usize]));
        let deleted = ctx.comm.sum_u64(doomed);
        let last = ctx.comm.sum_u64(work.len() as u64) == 0;
        after_round(round, deleted, last, states)?;
        if last {
            break;
        }
    }
    for s in states.iter_mut() {
        *s &= !state::DECIDED;
    }
    Ok(())
}

/// The owned undecided neighbours of every held row (owned or ghost) whose
/// state `from` selects, once per such pair (in cell order).
fn undecided_near(
    ctx: &Context,
    states: &[u8],
    owned: &std::ops::Range<usize>,
    from: impl Fn(u8) -> bool + Sync,
) -> Vec<u32> {
    let cells = ctx.plan.local_cells();
    (0..cells)
        .into_par_iter()
        .with_min_len(super::cells_per_task(cells))
        .map_init(Neighbourhood::default, |nb, c| {
            let mut out = Vec::new();
            ctx.visit_cell(
                nb,
                c,
                Search::InPlace,
                |j| undecided(states[j]) || from(states[j]),
                |j| from(states[j]),
                |_, _, conflicts| {
                    out.extend(
                        conflicts
                            .iter()
                            .filter(|&(j, _)| owned.contains(&j) && undecided(states[j]))
                            .map(|(j, _)| j as u32),
                    );
                },
            );
            out
        })
        .flatten_iter()
        .collect()
}
