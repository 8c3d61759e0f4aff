//! Least-overlapped-first deletion (`--algorithm priority`): a minimum-degree
//! greedy independent set, run in synchronous rounds so that it is
//! deterministic and distributes. Each round every undecided particle counts
//! its undecided conflicting neighbours (its degree); a particle whose
//! (degree, priority) is smaller than that of every undecided neighbour is
//! kept, and the neighbours of kept particles are deleted.

use super::{state, Context};
use crate::ghost;
use rayon::prelude::*;

fn undecided(s: u8) -> bool {
    s & state::DECIDED == 0
}

/// Runs the rounds; `after_round(round, kept so far this round, deleted this round, states)`.
pub fn run(ctx: &Context, states: &mut [u8], mut after_round: impl FnMut(u64, u64, &[u8])) {
    let n = ctx.particles.len();
    // Particles already deleted are decided; the rest start undecided.
    for s in states.iter_mut() {
        if *s & state::DELETED != 0 {
            *s |= state::DECIDED;
        } else {
            *s &= !state::DECIDED;
        }
    }
    let mut degree = vec![0u32; n];
    let mut work = ctx.owned_where(|i| undecided(states[i]));
    let key = |i: usize, degree: &[u32]| (degree[i], ctx.priority(i));
    let mut round = 0;
    loop {
        round += 1;
        let snapshot: &[u8] = states;
        let degrees: Vec<u32> = work
            .par_iter()
            .map(|&i| {
                let mut d = 0;
                ctx.for_each_conflict(i as usize, |j| {
                    d += undecided(snapshot[j]) as u32;
                    true
                });
                d
            })
            .collect();
        for (&i, d) in work.iter().zip(degrees) {
            degree[i as usize] = d;
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.particles, &mut degree);
        let snapshot: &[u8] = states;
        let degree_now: &[u32] = &degree;
        let chosen: Vec<u32> = work
            .par_iter()
            .copied()
            .filter(|&i| {
                let mine = key(i as usize, degree_now);
                let mut least = true;
                ctx.for_each_conflict(i as usize, |j| {
                    if undecided(snapshot[j]) && key(j, degree_now) < mine {
                        least = false;
                    }
                    least
                });
                least
            })
            .collect();
        for &i in &chosen {
            states[i as usize] |= state::DECIDED;
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.particles, states);
        let snapshot: &[u8] = states;
        let doomed: Vec<u32> = work
            .par_iter()
            .copied()
            .filter(|&i| {
                if !undecided(snapshot[i as usize]) {
                    return false;
                }
                let mut beaten = false;
                ctx.for_each_conflict(i as usize, |j| {
                    beaten = snapshot[j] & (state::DECIDED | state::DELETED) == state::DECIDED;
                    !beaten
                });
                beaten
            })
            .collect();
        for &i in &doomed {
            states[i as usize] |= state::DECIDED | state::DELETED;
        }
        ghost::refresh_halo(ctx.plan, ctx.comm, ctx.particles, states);
        work.retain(|&i| undecided(states[i as usize]));
        let deleted = ctx.comm.sum_u64(doomed.len() as u64);
        after_round(round, deleted, states);
        if ctx.comm.sum_u64(work.len() as u64) == 0 {
            break;
        }
    }
    for s in states.iter_mut() {
        *s &= !state::DECIDED;
    }
}
