//! Algorithm 2 of the seed: with threshold m from the starting value down to
//! 1, visit particles in priority order and delete each whose current count
//! of overlapping neighbours is at least m; counts fall as neighbours go, so
//! a particle's count is taken when it is visited, after every earlier
//! neighbour has been decided.
//!
//! Counts are counted once and then kept exact by decrementing the
//! neighbours of every deleted particle (ghosts included), so a round costs
//! work in proportion to its candidates and deletions, not to all particles.

use super::{load, state, Context};
use crate::ghost;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};

/// The figures of one round, for the trace.
#[derive(Debug, Clone, Copy)]
pub struct Round {
    pub threshold: u32,
    pub deleted: u64,
    /// Pairs overlapping beyond the threshold after the round.
    pub overlapping_pairs: u64,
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
    let held = ctx.particles.len();
    let count: Vec<AtomicU32> = (0..held).map(|_| AtomicU32::new(0)).collect();
    {
        let snapshot: &[u8] = states;
        owned.clone().into_par_iter().for_each(|i| {
            if snapshot[i] & state::DELETED == 0 {
                let mut n = 0;
                ctx.for_each_conflict(i, |j| {
                    n += (snapshot[j] & state::DELETED == 0) as u32;
                    true
                });
                count[i].store(n, Ordering::Relaxed);
            }
        });
    }
    let top_count = |states: &[u8]| {
        let local = owned
            .clone()
            .into_par_iter()
            .filter(|&i| states[i] & state::DELETED == 0)
            .map(|i| count[i].load(Ordering::Relaxed))
            .max()
            .unwrap_or(0);
        ctx.comm.max_u64(local as u64) as u32
    };
    let mut m = start.unwrap_or(u32::MAX).min(top_count(states));
    while m >= 1 {
        let work = ctx.owned_where(|i| {
            states[i] & state::DELETED == 0 && count[i].load(Ordering::Relaxed) >= m
        });
        for &i in &work {
            states[i as usize] |= state::CANDIDATE;
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.particles, states);
        let candidates = ctx.comm.sum_u64(work.len() as u64);
        if candidates > 0 {
            ctx.decide(states, work, |i, s| {
                let mine = ctx.priority(i);
                let mut present = 0;
                let mut waiting = false;
                ctx.for_each_conflict(i, |j| {
                    let sj = load(s, j);
                    if sj & state::DELETED != 0 {
                        return true;
                    }
                    present += 1;
                    if sj & (state::CANDIDATE | state::DECIDED) == state::CANDIDATE
                        && ctx.priority(j) < mine
                    {
                        waiting = true;
                        return false;
                    }
                    true
                });
                (!waiting).then_some(present >= m)
            });
        }
        // Every particle deleted this round, owned or ghost, lowers the
        // counts of its owned neighbours still present.
        let gone: Vec<usize> = (0..held)
            .into_par_iter()
            .filter(|&i| {
                states[i] & (state::CANDIDATE | state::DELETED)
                    == (state::CANDIDATE | state::DELETED)
            })
            .collect();
        {
            let snapshot: &[u8] = states;
            gone.par_iter().for_each(|&i| {
                ctx.for_each_conflict(i, |j| {
                    if owned.contains(&j) && snapshot[j] & state::DELETED == 0 {
                        count[j].fetch_sub(1, Ordering::Relaxed);
                    }
                    true
                });
            });
        }
        let deleted = gone.iter().filter(|&&i| owned.contains(&i)).count() as u64;
        for s in states.iter_mut() {
            *s &= !(state::CANDIDATE | state::DECIDED);
        }
        // Each pair is counted once by each of its two particles' owners.
        let counted: u64 = owned
            .clone()
            .into_par_iter()
            .filter(|&i| states[i] & state::DELETED == 0)
            .map(|i| count[i].load(Ordering::Relaxed) as u64)
            .sum();
        let round = Round {
            threshold: m,
            deleted: ctx.comm.sum_u64(deleted),
            overlapping_pairs: ctx.comm.sum_u64(counted) / 2,
        };
        after_round(round, states);
        // Skip thresholds no particle reaches.
        m = (m - 1).min(top_count(states));
    }
}
