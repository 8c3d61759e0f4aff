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
///
/// Only the keys below a bound are sorted: the keys are uniform, so the
/// cut lies near `excess / total` of their range, and the bound starts at
/// twice that and doubles until deleting every key below it reaches the
/// target (the whole range at worst). At 1.43e8 spheres the cut deletes
/// 0.06 % of them, and the stage took 17 s when it sorted every key.
pub fn run(
    plan: &Plan,
    particles: &Particles,
    comm: &dyn Comm,
    states: &mut [u8],
    seed: u64,
    target_fixed: u128,
    side: Side,
) -> u64 {
    const ALL: u128 = 1 << 64;
    let owned = particles.owned(plan);
    let box_volume = plan.grid.volume();
    let key = |i: usize| mix(seed ^ salt::RANDOM_DELETE, particles.id[i]);
    let volume = |i: usize| volume_fixed(particles.r(i), box_volume);
    let states_now: &[u8] = states;
    // Still kept, and its key below `bound` (every key is below `ALL`).
    let kept_below = |i: usize, bound: u128| {
        states_now[i] & state::DELETED == 0 && (bound == ALL || (key(i) as u128) < bound)
    };
    // Volume of the particles left whose key is below `bound` (global).
    let volume_below = |bound: u128| -> u128 {
        let local: u128 = owned
            .clone()
            .into_par_iter()
            .filter(|&i| kept_below(i, bound))
            .map(volume)
            .sum();
        comm.sum_u128(local)
    };
    let total = volume_below(ALL);
    let done = |remaining: u128| match side {
        Side::AtMost => remaining <= target_fixed,
        Side::AtLeast => remaining < target_fixed,
    };
    if total <= target_fixed {
        return 0;
    }
    let share = (total - target_fixed) as f64 / total as f64;
    let mut bound = ((2.0 * share * ALL as f64) as u128).clamp(1, ALL);
    while bound < ALL && !done(total - volume_below(bound)) {
        bound = (2 * bound).min(ALL);
    }
    let mut keyed: Vec<(u64, u128, u32)> = owned
        .clone()
        .into_par_iter()
        .filter(|&i| kept_below(i, bound))
        .map(|i| (key(i), volume(i), i as u32))
        .collect();
    keyed.par_sort_unstable_by_key(|k| (k.0, k.2));
    let mut prefix = Vec::with_capacity(keyed.len() + 1);
    prefix.push(0u128);
    for k in &keyed {
        prefix.push(prefix.last().unwrap() + k.1);
    }
    // Volume removed when every key below `cut` (at most `bound`) goes.
    let removed_below = |cut: u128| -> u128 {
        let n = keyed.partition_point(|k| (k.0 as u128) < cut);
        comm.sum_u128(prefix[n])
    };
    // Smallest cut in [0, bound] whose removal reaches the target (AtMost),
    // or goes below it (AtLeast: the cut before that one is kept). The
    // removal at `bound` reaches it, so this is the smallest in [0, 2^64].
    let (mut lo, mut hi) = (0u128, bound);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if done(total - removed_below(mid)) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    let mut n = keyed.partition_point(|k| (k.0 as u128) < lo);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Local;
    use crate::grid::CellGrid;
    use crate::insert::{insert, InsertParams};
    use crate::measure::fixed_of;
    use crate::psd::SizeDistribution;

    /// The rule without the bound: every key sorted, the shortest prefix
    /// whose removal reaches the target (AtMost), or the longest that
    /// keeps it (AtLeast).
    fn reference(p: &Particles, plan: &Plan, seed: u64, target: u128, side: Side) -> Vec<bool> {
        let owned = p.owned(plan);
        let v = plan.grid.volume();
        let mut keyed: Vec<(u64, usize)> = owned
            .clone()
            .map(|i| (mix(seed ^ salt::RANDOM_DELETE, p.id[i]), i))
            .collect();
        keyed.sort_unstable();
        let mut remaining: u128 = owned.clone().map(|i| volume_fixed(p.r(i), v)).sum();
        let mut deleted = vec![false; p.len()];
        for &(_, i) in &keyed {
            let after = remaining - volume_fixed(p.r(i), v);
            let stop = match side {
                Side::AtMost => remaining <= target,
                Side::AtLeast => after < target,
            };
            if stop {
                break;
            }
            deleted[i] = true;
            remaining = after;
        }
        deleted
    }

    /// Small sets (where the keys below the first bound often fall short
    /// and it doubles), radii of one size and many, targets from a few
    /// deletions to nearly all: the same particles as the reference.
    #[test]
    fn the_bounded_cut_deletes_what_sorting_every_key_deletes() {
        for (sizes, edge) in [("1.0", 6.0), ("uniform:0.3,1.0", 5.0)] {
            let sizes = match sizes.parse::<f64>() {
                Ok(r) => SizeDistribution::Mono(r),
                Err(_) => SizeDistribution::parse(sizes, None).unwrap(),
            };
            let grid = CellGrid::new([0.0; 3], [edge; 3], [true; 3], 2.0 * sizes.r_max());
            let plan = Plan::new(grid, 0, 1).unwrap();
            for seed in 0..40 {
                let params = InsertParams {
                    seed,
                    sizes: &sizes,
                    insertion_fraction: 0.5,
                };
                let p = insert(&plan, &params);
                for target in [0.499, 0.45, 0.3, 0.05, 0.0] {
                    for side in [Side::AtMost, Side::AtLeast] {
                        let mut states = vec![0u8; p.len()];
                        let fixed = fixed_of(target);
                        let n = run(&plan, &p, &Local, &mut states, seed, fixed, side);
                        let want = reference(&p, &plan, seed, fixed, side);
                        let got: Vec<bool> =
                            states.iter().map(|s| s & state::DELETED != 0).collect();
                        assert_eq!(got, want, "seed {seed}, target {target}, {side:?}");
                        assert_eq!(n as usize, want.iter().filter(|&&d| d).count());
                    }
                }
            }
        }
    }
}
