//! Insertion: random candidate centres, cell by cell, each cell drawing from
//! its own stream seeded by (seed, global cell index). A rank generates its
//! halo cells too, so the first ghosts cost no message, and the candidates do
//! not depend on how the box is split.

use crate::grid::CellGrid;
use crate::particles::{CellBatch, Particles};
use crate::plan::Plan;
use crate::psd::SizeDistribution;
use crate::rng::{salt, CellStream};
use rayon::prelude::*;

/// Bits of an id that number the particles within their cell.
pub const CELL_SHIFT: u32 = 24;
/// Set in the ids of particles added after deletion (refill), so they never
/// collide with candidate ids.
pub const LATE_BIT: u64 = 1 << (CELL_SHIFT - 1);
/// Most candidates one cell may draw.
pub const MAX_PER_CELL: u64 = LATE_BIT - 1;

/// The global id of the `k`-th particle drawn in cell `cell`.
#[inline]
pub fn particle_id(cell: u64, k: u64) -> u64 {
    (cell << CELL_SHIFT) | k
}

/// What insertion draws.
#[derive(Debug, Clone)]
pub struct InsertParams<'a> {
    pub seed: u64,
    pub sizes: &'a SizeDistribution,
    /// Sum of candidate volumes / box volume.
    pub insertion_fraction: f64,
}

impl InsertParams<'_> {
    /// Expected draws per cell. Draws that would cross a wall are dropped, so
    /// the draws are scaled up by the expected kept volume per draw: the
    /// candidates kept then sum to the insertion fraction.
    pub fn mean_per_cell(&self, grid: &CellGrid) -> f64 {
        let cell_volume = grid.h.iter().product::<f64>();
        self.insertion_fraction * cell_volume / kept_volume_per_draw(grid, self.sizes)
    }
}

/// Expected sphere volume kept per draw: E[v(r) * P(a centre drawn uniformly
/// in the box lets the sphere fit between the walls | r)]. Exact for one
/// radius; for a distribution, a fixed-stream estimate (the same on every
/// rank and every run).
fn kept_volume_per_draw(grid: &CellGrid, sizes: &SizeDistribution) -> f64 {
    let fit = |r: f64| -> f64 {
        (0..3)
            .filter(|&a| !grid.periodic[a])
            .map(|a| (1.0 - 2.0 * r / grid.len[a]).max(0.0))
            .product()
    };
    let volume = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    match sizes {
        SizeDistribution::Mono(r) => volume(*r) * fit(*r),
        SizeDistribution::Poly(_) => {
            let mut stream = CellStream::new(0, salt::INSERT, u64::MAX);
            let n = 200_000;
            let kept: f64 = (0..n)
                .map(|_| {
                    let r = sizes.sample(&mut stream);
                    volume(r) * fit(r)
                })
                .sum::<f64>()
                / n as f64;
            kept * sizes.mean_volume() / {
                let mut stream = CellStream::new(0, salt::INSERT, u64::MAX);
                (0..n)
                    .map(|_| volume(sizes.sample(&mut stream)))
                    .sum::<f64>()
                    / n as f64
            }
        }
    }
}

/// True when a sphere of radius `r` at `p` lies inside every wall.
#[inline]
pub fn fits_walls(grid: &CellGrid, p: &[f64; 3], r: f64) -> bool {
    (0..3).all(|a| {
        grid.periodic[a] || (p[a] - r >= grid.lo[a] && p[a] + r <= grid.lo[a] + grid.len[a])
    })
}

/// Bits of a candidate's offset in its cell along each axis: a centre is
/// one of 2^16 points per axis of the cell (at `h / 65536` apart, a few
/// millionths of a diameter), so a candidate is stored in 6 bytes and every
/// decision on it is exact (see [`coordinate`]).
pub const OFFSET_BITS: u32 = 16;
const OFFSET_SCALE: f64 = 1.0 / (1u64 << OFFSET_BITS) as f64;

/// The centre coordinate along one axis of a candidate at offset `q` in a
/// cell whose lower face is at `lo`, of edge `h`. This is the definition of
/// a candidate's position: the store, the output and the deletion kernels
/// all use it (the kernels in exact lattice units of `h / 65536`).
#[inline]
pub fn coordinate(lo: f64, h: f64, q: u16) -> f64 {
    lo + h * ((q as f64 + 0.5) * OFFSET_SCALE)
}

/// One drawn candidate that fits the walls: its index among the cell's
/// kept candidates, radius, offset in the cell and centre.
pub struct Draw {
    pub k: u64,
    pub r: f64,
    pub offset: [u16; 3],
    pub centre: [f64; 3],
}

/// Draws the candidates of global cell `c` and hands each one that fits the
/// walls to `emit`. The count is a Poisson deviate; each candidate takes its
/// radius (polydisperse only), then one 64-bit word for its three offsets.
/// A candidate that would cross a wall is dropped; the kept ones are
/// numbered 0, 1, ... in draw order, which makes their ids implicit in the
/// store (`particle_id(cell, k)`).
pub fn draw_cell(
    grid: &CellGrid,
    params: &InsertParams,
    lambda: f64,
    c: [usize; 3],
    mut emit: impl FnMut(Draw),
) {
    let key = grid.index(c);
    let mut stream = CellStream::new(params.seed, salt::INSERT, key);
    let count = stream.poisson(lambda).min(MAX_PER_CELL);
    let lo = grid.cell_lo(c);
    let mut kept = 0;
    for _ in 0..count {
        let r = params.sizes.sample(&mut stream);
        let bits = stream.next_u64();
        let offset = [
            (bits >> 48) as u16,
            (bits >> 32) as u16,
            (bits >> 16) as u16,
        ];
        let centre = [0, 1, 2].map(|a| coordinate(lo[a], grid.h[a], offset[a]));
        if fits_walls(grid, &centre, r) {
            emit(Draw {
                k: kept,
                r,
                offset,
                centre,
            });
            kept += 1;
        }
    }
}

/// Draws the candidates of every local cell (owned and halo) into the full
/// particle store (f64 centres and ids): the start of relaxation.
pub fn insert(plan: &Plan, params: &InsertParams) -> Particles {
    let grid = &plan.grid;
    let lambda = params.mean_per_cell(grid);
    let pc = grid.plane_cells();
    let uniform = params.sizes.is_mono().then(|| params.sizes.r_max());
    let draw_plane = |slot: usize| {
        let mut batch = CellBatch::default();
        for c in slot * pc..(slot + 1) * pc {
            let cc = plan.coords_of_local(c);
            let key = grid.index(cc);
            let mut kept = 0;
            draw_cell(grid, params, lambda, cc, |d| {
                batch.position.push(d.centre);
                if uniform.is_none() {
                    batch.radius.push(d.r);
                }
                batch.id.push(particle_id(key, d.k));
                kept += 1;
            });
            batch.counts.push(kept);
        }
        batch
    };
    // Planes are drawn a group at a time so that the transient batches stay a
    // small fraction of the store.
    let group = 4 * rayon::current_num_threads().max(1);
    let slots: Vec<usize> = (0..plan.slots.len()).collect();
    let batches = slots
        .chunks(group)
        .flat_map(|chunk| chunk.par_iter().map(|&s| draw_plane(s)).collect::<Vec<_>>());
    Particles::from_batches(batches, plan.local_cells(), uniform)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(periodic: bool) -> (CellGrid, SizeDistribution) {
        let sizes = SizeDistribution::parse("uniform:0.5,1", None).unwrap();
        (
            CellGrid::new([1.0, -2.0, 0.0], [12.0, 8.0, 6.0], [periodic; 3], 2.0),
            sizes,
        )
    }

    #[test]
    fn candidates_do_not_depend_on_the_split() {
        let (grid, sizes) = setup(true);
        let params = InsertParams {
            seed: 11,
            sizes: &sizes,
            insertion_fraction: 1.5,
        };
        let alone = insert(&Plan::new(grid.clone(), 0, 1).unwrap(), &params);
        let mut ids = Vec::new();
        for r in 0..3 {
            let plan = Plan::new(grid.clone(), r, 3).unwrap();
            let part = insert(&plan, &params);
            let owned = part.owned(&plan);
            ids.extend_from_slice(&part.id[owned]);
        }
        assert_eq!(ids, alone.id);
    }

    #[test]
    fn walls_hold_every_candidate_and_density_matches() {
        let (grid, sizes) = setup(false);
        let params = InsertParams {
            seed: 3,
            sizes: &sizes,
            insertion_fraction: 2.0,
        };
        let p = insert(&Plan::new(grid.clone(), 0, 1).unwrap(), &params);
        for i in 0..p.len() {
            assert!(fits_walls(&grid, &p.position[i], p.r(i)));
        }
        let periodic = insert(&Plan::new(setup(true).0, 0, 1).unwrap(), &params);
        let volume: f64 = (0..periodic.len())
            .map(|i| 4.0 / 3.0 * std::f64::consts::PI * periodic.r(i).powi(3))
            .sum();
        let phi = volume / grid.volume();
        assert!((phi - 2.0).abs() < 0.15, "insertion fraction {phi}");
        // Every particle sits in the cell its id names.
        let plan = Plan::new(grid.clone(), 0, 1).unwrap();
        for c in 0..plan.local_cells() {
            for i in p.cell(c) {
                assert_eq!(p.id[i] >> CELL_SHIFT, grid.index(plan.coords_of_local(c)));
                assert_eq!(grid.coords_of(&p.position[i]), plan.coords_of_local(c));
            }
        }
    }
}
