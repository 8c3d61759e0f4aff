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

/// Deletes the particles with the smallest hash keys until the packing
/// fraction is at most `target` (given in fixed point, units of 2^-64 of the
/// box). Returns the number deleted.
pub fn run(
    plan: &Plan,
    particles: &Particles,
    comm: &dyn Comm,
    states: &mut [u8],
    seed: u64,
    target_fixed: u128,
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
    // Smallest cut in [0, 2^64] whose removal reaches the target.
    let (mut lo, mut hi) = (0u128, 1u128 << 64);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if total - removed_below(mid) <= target_fixed {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    let n = if lo > u64::MAX as u128 {
        keyed.len()
    } else {
        keyed.partition_point(|k| (k.0 as u128) < lo)
    };
    for k in &keyed[..n] {
        states[k.2 as usize] |= state::DELETED;
    }
    comm.sum_u64(n as u64)
}
