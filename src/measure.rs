//! Measurement: packing fraction (exact fixed-point sums, so every rank
//! count reports the same value) and overlap statistics over the owned
//! particles, each pair counted once, by the owner of its smaller id.

use crate::comm::Comm;
use crate::particles::{CellRows, Particles};
use crate::plan::Plan;
use rayon::prelude::*;
use std::f64::consts::PI;

/// 2^64 as a float: volumes are fixed-point fractions of the box volume.
const FIXED_ONE: f64 = 18_446_744_073_709_551_616.0;

/// A sphere's volume as a fixed-point fraction of the box (units of 2^-64).
#[inline]
pub fn volume_fixed(r: f64, box_volume: f64) -> u128 {
    (4.0 / 3.0 * PI * r * r * r / box_volume * FIXED_ONE) as u128
}

/// A fixed-point volume sum as a packing fraction.
pub fn fraction_of(fixed: u128) -> f64 {
    fixed as f64 / FIXED_ONE
}

/// Fixed-point volume of particles `range` whose `alive` flag holds.
pub fn local_volume(
    particles: &impl CellRows,
    range: std::ops::Range<usize>,
    alive: impl Fn(usize) -> bool + Sync,
    box_volume: f64,
) -> u128 {
    match particles.uniform_radius() {
        Some(r) => {
            range.into_par_iter().filter(|&i| alive(i)).count() as u128
                * volume_fixed(r, box_volume)
        }
        None => range
            .into_par_iter()
            .filter(|&i| alive(i))
            .map(|i| volume_fixed(particles.r(i), box_volume))
            .sum(),
    }
}

/// A packing fraction in fixed point.
pub fn fixed_of(fraction: f64) -> u128 {
    (fraction * FIXED_ONE) as u128
}

/// Global count and packing fraction of the owned particles for which `alive` holds.
pub fn measure_fraction(
    plan: &Plan,
    p: &impl CellRows,
    comm: &dyn Comm,
    alive: impl Fn(usize) -> bool + Sync,
) -> (u64, f64) {
    let (n, volume) = measure_fixed(plan, p, comm, alive);
    (n, fraction_of(volume))
}

/// Global count and fixed-point volume of the owned particles for which
/// `alive` holds.
pub fn measure_fixed(
    plan: &Plan,
    p: &impl CellRows,
    comm: &dyn Comm,
    alive: impl Fn(usize) -> bool + Sync,
) -> (u64, u128) {
    let owned = p.owned(plan);
    let n = owned.clone().into_par_iter().filter(|&i| alive(i)).count() as u64;
    let volume = local_volume(p, owned, &alive, plan.grid.volume());
    (comm.sum_u64(n), comm.sum_u128(volume))
}

/// Global figures of a set of particles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Particles.
    pub particles: u64,
    /// Packing fraction (exact sum of fixed-point volumes).
    pub packing_fraction: f64,
    /// Pairs whose spheres overlap at all.
    pub overlapping_pairs: u64,
    /// Largest overlap, relative to the smaller radius of the pair (0 if none).
    pub max_overlap: f64,
}

/// Relative overlap of particles `i` and `j` (negative: a gap).
#[inline]
pub fn relative_overlap(plan: &Plan, p: &Particles, i: usize, j: usize) -> f64 {
    let (ri, rj) = (p.r(i), p.r(j));
    let d = plan.grid.distance2(&p.position[i], &p.position[j]).sqrt();
    (ri + rj - d) / ri.min(rj)
}

/// Overlap statistics and packing fraction of the owned particles for which
/// `alive` holds, against every held particle for which it holds.
pub fn measure(
    plan: &Plan,
    p: &Particles,
    comm: &dyn Comm,
    alive: impl Fn(usize) -> bool + Sync,
) -> Stats {
    // Wide distributions (or spheres much smaller than the grid's cells):
    // the pairs found on levels of cells (the same pairs and the same f64
    // overlaps, so the same figures).
    let r_max = comm.max_f64(p.owned(plan).map(|i| p.r(i)).fold(0.0, f64::max));
    let levels = crate::near::choose(plan, comm, p, r_max);
    let near = if !crate::near::worth_it(plan, &levels) {
        None
    } else {
        crate::near::Near::new(plan, p, &levels).ok()
    };
    let (pairs, worst) = match &near {
        Some(near) => p
            .owned(plan)
            .into_par_iter()
            .with_min_len(256)
            .fold(
                || (0u64, 0.0f64, Vec::new()),
                |(mut pairs, mut worst, mut runs), i| {
                    if alive(i) {
                        near.visit(&p.position[i], p.r(i), &mut runs, |j| {
                            if p.id[j] > p.id[i] && alive(j) {
                                let rel = relative_overlap(plan, p, i, j);
                                if rel > 0.0 {
                                    pairs += 1;
                                    worst = worst.max(rel);
                                }
                            }
                            true
                        });
                    }
                    (pairs, worst, runs)
                },
            )
            .map(|(pairs, worst, _)| (pairs, worst))
            .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1.max(b.1))),
        None => single_grid_pairs(plan, p, &alive),
    };
    let (particles, packing_fraction) = measure_fraction(plan, p, comm, &alive);
    Stats {
        particles,
        packing_fraction,
        overlapping_pairs: comm.sum_u64(pairs),
        max_overlap: comm.max_f64(worst),
    }
}

/// Overlapping pairs and the largest overlap over the single grid.
fn single_grid_pairs(
    plan: &Plan,
    p: &Particles,
    alive: &(impl Fn(usize) -> bool + Sync),
) -> (u64, f64) {
    plan.owned_cells()
        .into_par_iter()
        .map(|c| {
            let mut pairs = 0u64;
            let mut worst = 0.0f64;
            let nb = plan.neighbour_cells(c);
            for i in p.cell(c) {
                if !alive(i) {
                    continue;
                }
                for &nc in nb.as_slice() {
                    for j in p.cell(nc as usize) {
                        if p.id[j] <= p.id[i] || !alive(j) {
                            continue;
                        }
                        let rel = relative_overlap(plan, p, i, j);
                        if rel > 0.0 {
                            pairs += 1;
                            worst = worst.max(rel);
                        }
                    }
                }
            }
            (pairs, worst)
        })
        .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1.max(b.1)))
}
