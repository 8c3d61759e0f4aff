//! Algorithm 1 of the seed: visit particles in priority order; keep the
//! current one and delete every particle overlapping it beyond the
//! threshold. Equivalently: a particle is kept unless an earlier kept
//! particle overlaps it (a greedy maximal independent set).

use super::{load, state, Context};

/// Runs algorithm 1 over the held particles; `states` gets `DELETED` on every
/// particle removed. Returns the halo exchange rounds used.
pub fn run(ctx: &Context, states: &mut [u8]) -> u64 {
    let work = ctx.owned_where(|i| states[i] & state::DELETED == 0);
    ctx.decide(states, work, |i, s| {
        let mine = ctx.priority(i);
        let mut waiting = false;
        let mut beaten = false;
        ctx.for_each_conflict(i, |j| {
            if load(s, j) & state::DELETED == 0 && ctx.priority(j) < mine {
                if load(s, j) & state::DECIDED != 0 {
                    beaten = true;
                    return false;
                }
                waiting = true;
            }
            true
        });
        if beaten {
            Some(true)
        } else if waiting {
            None
        } else {
            Some(false)
        }
    })
}
