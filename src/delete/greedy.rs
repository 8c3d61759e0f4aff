//! Algorithm 1 of the seed: visit particles in priority order; keep the
//! current one and delete every particle overlapping it beyond the
//! threshold. Equivalently: a particle is kept unless an earlier kept
//! particle overlaps it (a greedy maximal independent set).

use super::{load, state, Context};

/// Runs algorithm 1 over the held candidates; `states` gets `DELETED` on
/// every candidate removed. Returns the halo exchange rounds used.
pub fn run(ctx: &Context, states: &mut [u8]) -> u64 {
    ctx.decide(
        states,
        |s| s & state::DELETED == 0,
        |id, conflicts, s| {
            let mine = ctx.priority(id);
            let mut waiting = false;
            for (j, idj) in conflicts.iter() {
                let sj = load(s, j);
                if sj & state::DELETED == 0 && ctx.priority(idj) < mine {
                    if sj & state::DECIDED != 0 {
                        return Some(true);
                    }
                    waiting = true;
                }
            }
            if waiting {
                None
            } else {
                Some(false)
            }
        },
    )
}
