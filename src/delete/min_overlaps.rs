//! Algorithm 2 of the seed: with threshold m from the starting value down to
//! 1, visit particles in priority order and delete each whose current count
//! of overlapping neighbours is at least m; counts fall as neighbours go, so
//! a particle's count is taken when it is visited, after every earlier
//! neighbour has been decided.

use super::{state, Context};
use crate::ghost;
use rayon::prelude::*;

/// The figures of one round, for the trace.
#[derive(Debug, Clone, Copy)]
pub struct Round {
    pub threshold: u32,
    pub deleted: u64,
}

fn count_conflicts(ctx: &Context, states: &[u8], i: usize) -> u32 {
    let mut n = 0;
    ctx.for_each_conflict(i, |j| {
        n += (states[j] & state::DELETED == 0) as u32;
        true
    });
    n
}

/// Runs algorithm 2 from threshold `start` (None: the largest count present).
/// `after_round` sees each round's figures as it ends.
pub fn run(
    ctx: &Context,
    states: &mut [u8],
    start: Option<u32>,
    mut after_round: impl FnMut(Round, &[u8]),
) {
    let owned = ctx.particles.owned(ctx.plan);
    // Upper bounds of the counts: they only fall, so a particle whose bound
    // is below the threshold needs no recount.
    let mut bound: Vec<u32> = vec![0; ctx.particles.len()];
    bound[owned.clone()]
        .par_iter_mut()
        .enumerate()
        .for_each(|(k, b)| {
            let i = owned.start + k;
            if states[i] & state::DELETED == 0 {
                *b = count_conflicts(ctx, states, i);
            }
        });
    let largest = ctx
        .comm
        .max_u64(bound.iter().copied().max().unwrap_or(0) as u64) as u32;
    let mut m = start.unwrap_or(largest).min(largest);
    while m >= 1 {
        let snapshot: &[u8] = states;
        let counts: Vec<(u32, u32)> = owned
            .clone()
            .into_par_iter()
            .filter(|&i| snapshot[i] & state::DELETED == 0 && bound[i] >= m)
            .map(|i| (i as u32, count_conflicts(ctx, snapshot, i)))
            .collect();
        let mut work = Vec::new();
        for (i, n) in counts {
            bound[i as usize] = n;
            if n >= m {
                states[i as usize] |= state::CANDIDATE;
                work.push(i);
            }
        }
        let before = work.len();
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.particles, states);
        if ctx.comm.sum_u64(before as u64) > 0 {
            ctx.decide(states, work.clone(), |i, s| {
                let mut present = 0;
                let mut waiting = false;
                ctx.for_each_conflict(i, |j| {
                    if s[j] & state::DELETED != 0 {
                        return true;
                    }
                    present += 1;
                    if s[j] & (state::CANDIDATE | state::DECIDED) == state::CANDIDATE
                        && ctx.earlier(j, i)
                    {
                        waiting = true;
                        return false;
                    }
                    true
                });
                (!waiting).then_some(present >= m)
            });
        }
        let deleted = work
            .iter()
            .filter(|&&i| states[i as usize] & state::DELETED != 0)
            .count() as u64;
        for s in states.iter_mut() {
            *s &= !(state::CANDIDATE | state::DECIDED);
        }
        after_round(
            Round {
                threshold: m,
                deleted: ctx.comm.sum_u64(deleted),
            },
            states,
        );
        // Skip thresholds no particle can reach.
        let top = owned
            .clone()
            .filter(|&i| states[i] & state::DELETED == 0)
            .map(|i| bound[i])
            .max()
            .unwrap_or(0);
        let top = ctx.comm.max_u64(top as u64) as u32;
        m = (m - 1).min(top);
    }
}
