//! Refill: random sequential addition into the space deletion left empty.
//! Each owned cell makes a bounded number of attempts from its own stream;
//! cells are visited in colour phases (coordinates mod 2, a third colour for
//! the last plane of an odd periodic axis) so that no two cells of a phase
//! can touch each other's spheres: the result does not depend on the split
//! or the threads. Between phases the halos are rebuilt.

use crate::comm::Comm;
use crate::ghost;
use crate::insert::{fits_walls, particle_id, LATE_BIT};
use crate::near::Near;
use crate::particles::{CellBatch, Particles, Radii};
use crate::plan::Plan;
use crate::psd::SizeDistribution;
use crate::rng::{salt, CellStream};
use rayon::prelude::*;

/// The colour of cell coordinate `c` along `axis`.
fn colour(plan: &Plan, axis: usize, c: usize) -> usize {
    let n = plan.grid.n[axis];
    if plan.grid.periodic[axis] && n % 2 == 1 && c == n - 1 {
        2
    } else {
        c % 2
    }
}

/// True when a sphere at `p` of radius `r` overlaps nothing held near local
/// cell `cell` nor any of `added`.
/// (On levels of cells when `near` is given: the same test over the
/// same particles within reach.)
fn is_free(
    plan: &Plan,
    particles: &Particles,
    near: Option<(&Near, &mut Vec<(usize, usize)>)>,
    cell: usize,
    p: &[f64; 3],
    r: f64,
    added: &CellBatch,
) -> bool {
    let overlaps = |j: usize| {
        let reach = r + particles.r(j);
        plan.grid.distance2(p, &particles.position[j]) < reach * reach
    };
    match near {
        Some((near, runs)) => {
            if !near.visit(p, r, runs, |j| !overlaps(j)) {
                return false;
            }
        }
        None => {
            for &c in plan.neighbour_cells(cell).as_slice() {
                for j in particles.cell(c as usize) {
                    if overlaps(j) {
                        return false;
                    }
                }
            }
        }
    }
    added.position.iter().enumerate().all(|(k, q)| {
        let rq = if added.radius.is_empty() {
            r
        } else {
            added.radius[k]
        };
        let reach = r + rq;
        plan.grid.distance2(p, q) >= reach * reach
    })
}

/// The spheres one cell adds.
fn refill_cell(
    plan: &Plan,
    particles: &Particles,
    near: Option<&Near>,
    sizes: &SizeDistribution,
    seed: u64,
    attempts: u32,
    cell: usize,
) -> CellBatch {
    let c = plan.coords_of_local(cell);
    let key = plan.grid.index(c);
    let mut stream = CellStream::new(seed, salt::REFILL, key);
    let lo = plan.grid.cell_lo(c);
    let mut added = CellBatch::default();
    let mut runs = Vec::new();
    for k in 0..attempts as u64 {
        let r = sizes.sample(&mut stream);
        let p = [0, 1, 2].map(|a| lo[a] + plan.grid.h[a] * stream.uniform());
        if fits_walls(&plan.grid, &p, r)
            && is_free(
                plan,
                particles,
                near.map(|n| (n, &mut runs)),
                cell,
                &p,
                r,
                &added,
            )
        {
            added.position.push(p);
            if !sizes.is_mono() {
                added.radius.push(r);
            }
            added.id.push(particle_id(key, LATE_BIT | k));
        }
    }
    added
}

/// Adds up to `attempts` spheres per owned cell; returns the number added
/// (global). Halos are fresh on return. For a wide distribution the
/// overlap tests run on levels of cells (the same tests, so the same
/// result). Fallible: the level index may not fit.
pub fn refill(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    sizes: &SizeDistribution,
    seed: u64,
    attempts: u32,
) -> crate::Result<u64> {
    // The levels bound every radius the distribution can draw.
    let levels = crate::near::choose(plan, comm, particles, sizes.r_max());
    let owned = plan.owned_cells();
    let cells = plan.local_cells();
    let mut total = 0;
    for phase in 0..27 {
        let want = [phase / 9, (phase / 3) % 3, phase % 3];
        let in_phase: Vec<usize> = owned
            .clone()
            .filter(|&c| {
                let cc = plan.coords_of_local(c);
                (0..3).all(|a| colour(plan, a, cc[a]) == want[a])
            })
            .collect();
        if comm.sum_u64(in_phase.len() as u64) == 0 {
            continue;
        }
        let store: &Particles = particles;
        let near = if !crate::near::worth_it(plan, &levels) || in_phase.is_empty() {
            None
        } else {
            Some(Near::new(plan, store, &levels)?)
        };
        let additions: Vec<(usize, CellBatch)> = in_phase
            .par_iter()
            .map(|&c| {
                let batch = refill_cell(plan, store, near.as_ref(), sizes, seed, attempts, c);
                (c, batch)
            })
            .filter(|(_, b)| !b.id.is_empty())
            .collect();
        total += additions
            .iter()
            .map(|(_, b)| b.id.len() as u64)
            .sum::<u64>();
        if !additions.is_empty() {
            *particles = merged(particles, cells, &additions);
        }
        ghost::rebuild_halo(plan, comm, particles);
    }
    Ok(comm.sum_u64(total))
}

/// The store with each cell's additions appended after its particles (late
/// ids sort after candidate ids, so cells stay in id order).
fn merged(particles: &Particles, cells: usize, additions: &[(usize, CellBatch)]) -> Particles {
    let uniform = match &particles.radius {
        Radii::Uniform(r) => Some(*r),
        Radii::PerParticle(_) => None,
    };
    let extra: usize = additions.iter().map(|(_, b)| b.id.len()).sum();
    let mut out = Particles::empty(0, uniform);
    out.cell_start = Vec::with_capacity(cells + 1);
    out.position.reserve_exact(particles.len() + extra);
    out.id.reserve_exact(particles.len() + extra);
    let mut next = additions.iter().peekable();
    for c in 0..cells {
        out.cell_start.push(out.id.len() as u32);
        let range = particles.cell(c);
        out.position
            .extend_from_slice(&particles.position[range.clone()]);
        out.id.extend_from_slice(&particles.id[range.clone()]);
        if let (Radii::PerParticle(dst), Radii::PerParticle(src)) =
            (&mut out.radius, &particles.radius)
        {
            dst.extend_from_slice(&src[range]);
        }
        if let Some((_, add)) = next.next_if(|(ac, _)| *ac == c) {
            out.position.extend_from_slice(&add.position);
            out.id.extend_from_slice(&add.id);
            if let Radii::PerParticle(dst) = &mut out.radius {
                dst.extend_from_slice(&add.radius);
            }
        }
    }
    out.cell_start.push(out.id.len() as u32);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Local;
    use crate::grid::CellGrid;

    /// On a wide distribution the free-space test on levels of cells gives
    /// the answer of the 27-cell scan, for probes anywhere (walls and
    /// periodic axes).
    #[test]
    fn free_space_on_levels_equals_the_single_grid_scan() {
        let sizes = SizeDistribution::parse("lognormal:0.05,0.6", None).unwrap();
        for periodic in [[false; 3], [true, false, true]] {
            let grid = CellGrid::new([0.0; 3], [6.0, 3.0, 3.5], periodic, 2.0 * sizes.r_max());
            let plan = Plan::new(grid, 0, 1).unwrap();
            let params = crate::insert::InsertParams {
                seed: 3,
                sizes: &sizes,
                insertion_fraction: 0.3,
            };
            let particles = crate::candidates::insert(&plan, &params)
                .unwrap()
                .survivors(&plan, |_| true)
                .unwrap();
            let levels = crate::near::choose(&plan, &Local, &particles, sizes.r_max());
            assert!(crate::near::worth_it(&plan, &levels), "{levels:?}");
            let near = Near::new(&plan, &particles, &levels).unwrap();
            let mut stream = CellStream::new(7, salt::REFILL, 0);
            let (mut runs, mut free) = (Vec::new(), 0);
            let none = CellBatch::default();
            for _ in 0..20_000 {
                let r = sizes.sample(&mut stream);
                let p = [0, 1, 2].map(|a| plan.grid.len[a] * stream.uniform());
                let cell = plan.local_of_coords(plan.grid.coords_of(&p)).unwrap();
                let single = is_free(&plan, &particles, None, cell, &p, r, &none);
                let levels = is_free(
                    &plan,
                    &particles,
                    Some((&near, &mut runs)),
                    cell,
                    &p,
                    r,
                    &none,
                );
                assert_eq!(single, levels, "{p:?} {r}");
                free += single as usize;
            }
            assert!(free > 100 && free < 19_900, "{free}");
        }
    }
}
