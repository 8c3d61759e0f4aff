//! Refill: random sequential addition into the space deletion left empty.
//! Each owned cell makes a bounded number of attempts from its own stream;
//! cells are visited in colour phases (coordinates mod 2, a third colour for
//! the last plane of an odd periodic axis) so that no two cells of a phase
//! can touch each other's spheres: the result does not depend on the split
//! or the threads. Between phases the halos are rebuilt.

use crate::comm::Comm;
use crate::ghost;
use crate::insert::{fits_walls, particle_id, LATE_BIT};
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
fn is_free(
    plan: &Plan,
    particles: &Particles,
    cell: usize,
    p: &[f64; 3],
    r: f64,
    added: &CellBatch,
) -> bool {
    for &c in plan.neighbour_cells(cell).as_slice() {
        for j in particles.cell(c as usize) {
            let reach = r + particles.r(j);
            if plan.grid.distance2(p, &particles.position[j]) < reach * reach {
                return false;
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
    for k in 0..attempts as u64 {
        let r = sizes.sample(&mut stream);
        let p = [0, 1, 2].map(|a| lo[a] + plan.grid.h[a] * stream.uniform());
        if fits_walls(&plan.grid, &p, r) && is_free(plan, particles, cell, &p, r, &added) {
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
/// (global). Halos are fresh on return.
pub fn refill(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    sizes: &SizeDistribution,
    seed: u64,
    attempts: u32,
) -> u64 {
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
        let additions: Vec<(usize, CellBatch)> = in_phase
            .par_iter()
            .map(|&c| (c, refill_cell(plan, store, sizes, seed, attempts, c)))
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
    comm.sum_u64(total)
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
