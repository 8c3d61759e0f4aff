//! Deletion: turning overlapping candidates into a packing without overlaps.
//!
//! The seed's algorithms are sequential: visit particles in an order, decide
//! each from the decisions already made. Here the order is an id-derived
//! priority, and a particle is decided once every earlier neighbour it
//! depends on is decided: the result equals the one-process sequential
//! result exactly, for any number of ranks or threads. Each rank sweeps its
//! undecided particles in memory order until a sweep decides nothing, then
//! the ranks refresh their halo states and go on.
//!
//! * [`greedy`]: algorithm 1 (keep, delete what overlaps it, move on);
//! * [`min_overlaps`]: algorithm 2 (delete the most overlapped first, rounds
//!   of decreasing threshold, counts updated as particles go);
//! * [`to_target`]: random deletion down to a target packing fraction.

pub mod greedy;
pub mod min_overlaps;
pub mod priority;
pub mod to_target;

use crate::comm::Comm;
use crate::ghost;
use crate::particles::{Particles, Radii};
use crate::plan::Plan;
use crate::rng;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU8, Ordering};

/// Bits of a particle's deletion state.
pub mod state {
    /// The particle is gone.
    pub const DELETED: u8 = 1;
    /// The particle's fate in the current pass is settled.
    pub const DECIDED: u8 = 2;
    /// The particle takes part in the current round (algorithm 2).
    pub const CANDIDATE: u8 = 4;
}

/// What the deletion algorithms look at: the held particles, their cells and
/// the overlap that counts as a conflict.
pub struct Context<'a> {
    pub plan: &'a Plan,
    pub particles: &'a Particles,
    pub comm: &'a dyn Comm,
    /// Local cell of every held particle.
    pub cell_of: Vec<u32>,
    /// Overlaps up to this fraction of the smaller radius are tolerated.
    pub threshold: f64,
    /// Seed of the visiting priority.
    pub seed: u64,
    priorities: rng::Priorities,
}

impl<'a> Context<'a> {
    pub fn new(
        plan: &'a Plan,
        particles: &'a Particles,
        comm: &'a dyn Comm,
        threshold: f64,
        seed: u64,
    ) -> Self {
        Context {
            plan,
            particles,
            comm,
            cell_of: particles.cell_of_each(),
            threshold,
            seed,
            priorities: rng::Priorities::new(seed),
        }
    }

    /// The visiting priority of particle `i` (smaller comes first).
    #[inline]
    pub fn priority(&self, i: usize) -> (u64, u64) {
        self.priorities.of(self.particles.id[i])
    }

    /// Calls `f(j)` for every other held particle `j` that overlaps `i` by
    /// more than the threshold, in (cell, id) order; `f` returns false to stop.
    #[inline]
    pub fn for_each_conflict(&self, i: usize, f: impl FnMut(usize) -> bool) {
        // One loop, monomorphised twice: a single radius needs no lookups.
        match &self.particles.radius {
            Radii::Uniform(r) => {
                let reach = (2.0 - self.threshold) * r;
                self.scan(i, |_| reach, f)
            }
            Radii::PerParticle(v) => {
                let ri = v[i];
                let t = self.threshold;
                self.scan(i, |j| ri + v[j] - t * ri.min(v[j]), f)
            }
        }
    }

    #[inline(always)]
    fn scan(&self, i: usize, reach: impl Fn(usize) -> f64, mut f: impl FnMut(usize) -> bool) {
        let p = self.particles;
        let pi = p.position[i];
        let nb = self.plan.neighbour_images(self.cell_of[i] as usize);
        for (c, shift) in nb.as_slice() {
            let base = [pi[0] - shift[0], pi[1] - shift[1], pi[2] - shift[2]];
            for j in p.cell(*c as usize) {
                let q = &p.position[j];
                let d = [q[0] - base[0], q[1] - base[1], q[2] - base[2]];
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let r = reach(j);
                if d2 < r * r && j != i && !f(j) {
                    return;
                }
            }
        }
    }

    /// Owned particle indices for which `pick` holds.
    pub fn owned_where(&self, pick: impl Fn(usize) -> bool + Sync) -> Vec<u32> {
        self.particles
            .owned(self.plan)
            .into_par_iter()
            .filter(|&i| pick(i))
            .map(|i| i as u32)
            .collect()
    }

    /// Decides every particle in `work` by `rule`, which sees the states and
    /// returns `None` to wait, `Some(true)` to delete, `Some(false)` to keep.
    /// Decided particles get `DECIDED` (and `DELETED`). Returns the number of
    /// halo exchange rounds used.
    pub fn decide(
        &self,
        states: &mut [u8],
        mut work: Vec<u32>,
        rule: impl Fn(usize, &[AtomicU8]) -> Option<bool> + Sync,
    ) -> u64 {
        let mut rounds = 0;
        loop {
            rounds += 1;
            loop {
                let shared = as_atomic(states);
                // Sweeps in memory order (cache-friendly), decisions written
                // in place. A rule decides only from earlier neighbours that
                // are already decided, and those never change again, so a
                // state read too early only postpones a decision to the next
                // sweep: the result is the sequential one whatever the
                // thread timing.
                let chunk = (work.len() / (4 * rayon::current_num_threads()).max(1)).max(1024);
                let decided: usize = work
                    .par_chunks(chunk)
                    .map(|part| {
                        let mut n = 0;
                        for &i in part {
                            if let Some(delete) = rule(i as usize, shared) {
                                let bits = state::DECIDED | if delete { state::DELETED } else { 0 };
                                shared[i as usize].fetch_or(bits, Ordering::Relaxed);
                                n += 1;
                            }
                        }
                        n
                    })
                    .sum();
                work.retain(|&i| states[i as usize] & state::DECIDED == 0);
                if decided == 0 || work.is_empty() {
                    break;
                }
            }
            ghost::refresh_halo(self.plan, self.comm, self.particles, states);
            if self.comm.sum_u64(work.len() as u64) == 0 {
                return rounds;
            }
        }
    }
}

/// The states as atomics, for in-place parallel sweeps.
fn as_atomic(states: &mut [u8]) -> &[AtomicU8] {
    // SAFETY: AtomicU8 has the size, alignment and bit validity of u8, and
    // the exclusive borrow guarantees no non-atomic access meanwhile.
    unsafe { &*(states as *mut [u8] as *const [AtomicU8]) }
}

/// Reads one state during a sweep.
#[inline]
pub fn load(states: &[AtomicU8], i: usize) -> u8 {
    states[i].load(Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Local;
    use crate::grid::CellGrid;

    /// Runs algorithm 1 or 2 over hand-placed unit spheres whose ids fix the
    /// visiting order (priorities are hashes, so ids are chosen by rank).
    fn survivors(spheres: &[([f64; 3], f64)], algorithm: u8, visit_first: usize) -> Vec<usize> {
        let grid = CellGrid::new([0.0; 3], [12.0; 3], [false; 3], 2.0);
        let plan = Plan::new(grid, 0, 1).unwrap();
        let seed = 5;
        // Pick ids so that sphere `visit_first` has the earliest priority.
        let mut ids: Vec<u64> = (0..64).collect();
        ids.sort_by_key(|&id| rng::priority(seed, id));
        let mut assigned: Vec<u64> = ids[..spheres.len()].to_vec();
        assigned.swap(0, visit_first);
        let with_ids: Vec<_> = spheres
            .iter()
            .zip(&assigned)
            .map(|(s, &id)| (s.0, s.1, id))
            .collect();
        let particles = Particles::from_spheres(&plan, &with_ids);
        let ctx = Context::new(&plan, &particles, &Local, 0.0, seed);
        let mut states = vec![0u8; particles.len()];
        match algorithm {
            1 => {
                greedy::run(&ctx, &mut states);
            }
            _ => min_overlaps::run(&ctx, &mut states, None, |_, _| {}),
        }
        let mut out: Vec<usize> = (0..particles.len())
            .filter(|&i| states[i] & state::DELETED == 0)
            .map(|i| {
                assigned
                    .iter()
                    .position(|&id| id == particles.id[i])
                    .unwrap()
            })
            .collect();
        out.sort();
        out
    }

    /// The seed's Example 1: a centre sphere overlapping four that do not
    /// overlap each other. Visiting the centre first, algorithm 1 keeps only
    /// it; algorithm 2 deletes the centre and keeps the four.
    #[test]
    fn seed_example_1_star() {
        let c = [6.0, 6.0, 6.0];
        let star = [
            (c, 1.0),
            ([c[0] + 1.5, c[1], c[2]], 1.0),
            ([c[0] - 1.5, c[1], c[2]], 1.0),
            ([c[0], c[1] + 1.5, c[2]], 1.0),
            ([c[0], c[1] - 1.5, c[2]], 1.0),
        ];
        assert_eq!(survivors(&star, 1, 0), vec![0]);
        assert_eq!(survivors(&star, 2, 0), vec![1, 2, 3, 4]);
    }

    /// The seed's Example 2: a chain of three where the ends do not touch.
    /// Both algorithms keep the two ends (algorithm 2 removes the middle, the
    /// most overlapped; algorithm 1 visiting an end first deletes the middle).
    #[test]
    fn seed_example_2_chain() {
        let chain = [
            ([3.0, 6.0, 6.0], 1.0),
            ([4.5, 6.0, 6.0], 1.0),
            ([6.0, 6.0, 6.0], 1.0),
        ];
        assert_eq!(survivors(&chain, 1, 0), vec![0, 2]);
        assert_eq!(survivors(&chain, 2, 0), vec![0, 2]);
        // Visiting the middle first, algorithm 1 keeps only the middle.
        assert_eq!(survivors(&chain, 1, 1), vec![1]);
    }

    /// Against a plain sequential implementation in priority order, on
    /// random polydisperse candidates.
    #[test]
    fn rounds_equal_the_sequential_algorithms() {
        let grid = CellGrid::new([0.0; 3], [10.0, 9.0, 8.0], [true, false, true], 2.0);
        let plan = Plan::new(grid.clone(), 0, 1).unwrap();
        let sizes = crate::psd::SizeDistribution::parse("uniform:0.4,1", None).unwrap();
        let params = crate::insert::InsertParams {
            seed: 9,
            sizes: &sizes,
            insertion_fraction: 2.0,
        };
        let p = crate::insert::insert(&plan, &params);
        let ctx = Context::new(&plan, &p, &Local, 0.0, 9);
        let n = p.len();
        let conflicts: Vec<Vec<usize>> = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| {
                        j != i
                            && grid.distance2(&p.position[i], &p.position[j]).sqrt()
                                < p.r(i) + p.r(j)
                    })
                    .collect()
            })
            .collect();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| rng::priority(9, p.id[i]));
        // Algorithm 1, sequentially.
        let mut alive = vec![true; n];
        for &i in &order {
            if alive[i] {
                for &j in &conflicts[i] {
                    alive[j] = false;
                }
            }
        }
        let mut states = vec![0u8; n];
        greedy::run(&ctx, &mut states);
        assert_eq!(
            alive,
            states
                .iter()
                .map(|s| s & state::DELETED == 0)
                .collect::<Vec<_>>()
        );
        // Algorithm 2, sequentially.
        let mut alive = vec![true; n];
        let count = |alive: &[bool], i: usize| conflicts[i].iter().filter(|&&j| alive[j]).count();
        let top = (0..n).map(|i| count(&alive, i)).max().unwrap();
        for m in (1..=top).rev() {
            for &i in &order {
                if alive[i] && count(&alive, i) >= m {
                    alive[i] = false;
                }
            }
        }
        let mut states = vec![0u8; n];
        min_overlaps::run(&ctx, &mut states, None, |_, _| {});
        assert_eq!(
            alive,
            states
                .iter()
                .map(|s| s & state::DELETED == 0)
                .collect::<Vec<_>>()
        );
        assert!(alive.iter().filter(|&&a| a).count() > 10);
    }
}
