//! Random deletion down to a target packing fraction, as the seed does after
//! algorithm 2. "Random" is a hash of the id, and the cut is found by a
//! binary search over that hash with exact fixed-point volume sums, so every
//! rank count deletes the same particles.

use super::state;
use crate::comm::Comm;
use crate::measure::volume_fixed;
use crate::particles::Particles;
use crate::plan::Plan;
use crate::rng::{mix, salt};
use rayon::prelude::*;

/// Which side of the target the packing may end on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Delete until the packing fraction is at most the target (the seed's rule).
    AtMost,
    /// Delete as much as keeps the packing fraction at least the target
    /// (relaxation must not claim a target it does not hold).
    AtLeast,
}

/// Deletes the particles with the smallest hash keys until the packing
/// fraction is on `side` of `target` (given in fixed point, units of 2^-64
/// of the box) and as close to it as one particle allows. Returns the
/// number deleted.
pub fn run(
    plan: &Plan,
    particles: &Particles,
    comm: &dyn Comm,
    states: &mut [u8],
    seed: u64,
    target_fixed: u128,
    side: Side,
) -> u64 {
    let owned = particles.owned(plan);
    let box_volume = plan.grid.volume();
    let mut keyed: Vec<(u64, u128, u32)> = owned
        .clone()
        .into_par_iter()
        .filter(|&i| states[i] & state::DELETED == 0)
        .map(|i| {
            (
                mix(seed ^ salt::RANDOM_DELETE, particles.id[i]),
                volume_fixed(particles.r(i), box_volume),
                i as u32,
            )
        })
        .collect();
    keyed.par_sort_unstable_by_key(|k| (k.0, k.2));
    let mut prefix = Vec::with_capacity(keyed.len() + 1);
    prefix.push(0u128);
    for k in &keyed {
        prefix.push(prefix.last().unwrap() + k.1);
    }
    let total = comm.sum_u128(*prefix.last().unwrap());
    let done = |remaining: u128| match side {
        Side::AtMost => remaining <= target_fixed,
        Side::AtLeast => remaining < target_fixed,
    };
    if total <= target_fixed {
        return 0;
    }
    // Volume removed when every key below `cut` goes.
    let removed_below = |cut: u128| -> u128 {
        let n = if cut > u64::MAX as u128 {
            keyed.len()
        } else {
            keyed.partition_point(|k| (k.0 as u128) < cut)
        };
        comm.sum_u128(prefix[n])
    };
    // Smallest cut in [0, 2^64] whose removal reaches the target (AtMost),
    // or goes below it (AtLeast: the cut before that one is kept).
    let (mut lo, mut hi) = (0u128, 1u128 << 64);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if done(total - removed_below(mid)) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    let mut n = if lo > u64::MAX as u128 {
        keyed.len()
    } else {
        keyed.partition_point(|k| (k.0 as u128) < lo)
    };
    if side == Side::AtLeast {
        // Keep the last particle whose removal went below the target: the
        // cut just under `lo` removes exactly the keys below lo - 1.
        n = keyed.partition_point(|k| (k.0 as u128) < lo.saturating_sub(1));
    }
    for k in &keyed[..n] {
        states[k.2 as usize] |= state::DELETED;
    }
    comm.sum_u64(n as u64)
}
