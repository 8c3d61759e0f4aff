//! Insertion: random candidate centres, cell by cell, each cell drawing from
//! its own stream seeded by (seed, global cell index). A rank generates its
//! halo cells too, so the first ghosts cost no message, and the candidates do
//! not depend on how the box is split.
//!
//! Relaxation must draw at least the volume its target needs:
//! [`insert_at_least`] adds draw rounds (round k of a cell from the stream
//! keyed by (seed, cell, k)) until the exact global volume sum reaches it.

use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::grid::CellGrid;
use crate::measure;
use crate::particles::{CellBatch, Particles};
use crate::plan::Plan;
use crate::psd::{RadiusCode, SizeDistribution};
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

/// The share of the box where a centre lets a sphere of radius `r` fit
/// between the walls (1 in a periodic box).
fn fit(grid: &CellGrid, r: f64) -> f64 {
    (0..3)
        .filter(|&a| !grid.periodic[a])
        .map(|a| (1.0 - 2.0 * r / grid.len[a]).max(0.0))
        .product()
}

/// The walls' correction of the radius law. A centre drawn uniformly in the
/// box keeps a sphere of radius `r` with probability `fit(r)`, so the kept
/// radii would be thinned towards the large ones (`Π (1 - 2 r / L)`). The
/// radii are therefore drawn from the law tilted by `1 / fit(r)` (a draw
/// is kept with probability `fit(r_max) / fit(r)`, else drawn again), and
/// the spheres kept inside the walls follow the law itself: each radius's
/// centres are uniform in the box shrunk by it, as if the radius were drawn
/// first and the centre then. None for one radius, without walls, or when
/// the largest radius cannot fit (the draws are then kept as drawn).
#[derive(Debug, Clone, Copy)]
struct WallTilt {
    /// `fit(r_max)`.
    fit_max: f64,
}

impl WallTilt {
    fn of(grid: &CellGrid, sizes: &SizeDistribution) -> Option<Self> {
        let fit_max = fit(grid, sizes.r_max());
        (!sizes.is_mono() && grid.periodic.contains(&false) && fit_max > 0.0)
            .then_some(WallTilt { fit_max })
    }

    /// Whether a drawn radius `r` is taken, for a uniform `u` in [0, 1).
    #[inline]
    fn takes(&self, grid: &CellGrid, r: f64, u: f64) -> bool {
        u * fit(grid, r) < self.fit_max
    }
}

/// Expected sphere volume kept per draw: E[v(r) * P(a centre drawn uniformly
/// in the box lets the sphere fit between the walls | r)] over the law the
/// radii are drawn from (tilted by [`WallTilt`]: then `E[v] / E[1 / fit]`).
/// Exact for one radius; for a distribution, a fixed-stream estimate (the
/// same on every rank and every run).
fn kept_volume_per_draw(grid: &CellGrid, sizes: &SizeDistribution) -> f64 {
    let volume = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    match sizes {
        SizeDistribution::Mono(r) => volume(*r) * fit(grid, *r),
        SizeDistribution::Poly(_) if WallTilt::of(grid, sizes).is_some() => {
            sizes.mean_volume() / sizes.fixed_sample_mean(|r| 1.0 / fit(grid, r))
        }
        SizeDistribution::Poly(_) => {
            sizes.fixed_sample_mean(|r| volume(r) * fit(grid, r)) * sizes.mean_volume()
                / sizes.fixed_sample_mean(volume)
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
    /// The radius's code when drawn with one ([`draw_cell`]), else 0.
    pub code: u16,
    pub offset: [u16; 3],
    pub centre: [f64; 3],
}

/// Draws the candidates of global cell `c` and hands each one that fits the
/// walls to `emit`. The count is a Poisson deviate; each candidate takes its
/// radius (polydisperse only; with walls from the tilted law of
/// [`WallTilt`]), then one 64-bit word for its three offsets.
/// A candidate that would cross a wall is dropped; the kept ones are
/// numbered 0, 1, ... in draw order, which makes their ids implicit in the
/// store (`particle_id(cell, k)`). With a radius code each radius is
/// snapped to its code's radius before the centre is drawn.
pub fn draw_cell(
    grid: &CellGrid,
    params: &InsertParams,
    code: Option<&RadiusCode>,
    lambda: f64,
    c: [usize; 3],
    emit: impl FnMut(Draw),
) {
    draw_cell_in_round(grid, params, code, lambda, c, 0, 0, emit);
}

/// How many candidates [`draw_cell`] keeps in global cell `c`. Where no
/// sphere of the cell can reach a wall (the cell is at least one cell away
/// from every wall, and a cell's edge is at least a largest diameter), none
/// is dropped, so the count is the Poisson deviate alone, read from the
/// start of the same stream without drawing the candidates (the radius
/// tilt only draws radii again, never fewer candidates); elsewhere they are
/// drawn.
pub fn count_cell(
    grid: &CellGrid,
    params: &InsertParams,
    code: Option<&RadiusCode>,
    lambda: f64,
    c: [usize; 3],
) -> u64 {
    if away_from_walls(grid, params.sizes, c) {
        let mut stream = CellStream::new(params.seed, salt::insert_round(0), grid.index(c));
        return stream.poisson(lambda).min(MAX_PER_CELL);
    }
    let mut n = 0;
    draw_cell(grid, params, code, lambda, c, |_| n += 1);
    n
}

/// True when no sphere of `sizes` centred in cell `c` can reach a wall: the
/// cell is at least one cell away from every wall and a cell's edge is at
/// least a largest diameter (then [`fits_walls`] holds with a margin of
/// half an edge, far beyond rounding).
#[inline]
fn away_from_walls(grid: &CellGrid, sizes: &SizeDistribution, c: [usize; 3]) -> bool {
    let reach = 2.0 * sizes.r_max();
    (0..3).all(|a| grid.periodic[a] || (c[a] >= 1 && c[a] + 2 <= grid.n[a] && grid.h[a] >= reach))
}

/// [`draw_cell`] for insertion round `round` of a cell that holds `first`
/// particles from the earlier rounds: the stream is the cell's for the
/// round (`salt::insert_round`), and the kept draws are numbered from
/// `first` on (at most [`MAX_PER_CELL`] in all).
#[allow(clippy::too_many_arguments)]
fn draw_cell_in_round(
    grid: &CellGrid,
    params: &InsertParams,
    code: Option<&RadiusCode>,
    lambda: f64,
    c: [usize; 3],
    round: u32,
    first: u64,
    mut emit: impl FnMut(Draw),
) {
    let key = grid.index(c);
    let mut stream = CellStream::new(params.seed, salt::insert_round(round), key);
    let count = stream
        .poisson(lambda)
        .min(MAX_PER_CELL.saturating_sub(first));
    let lo = grid.cell_lo(c);
    let mut kept = first;
    let tilt = WallTilt::of(grid, params.sizes);
    let inside = away_from_walls(grid, params.sizes, c);
    for _ in 0..count {
        let drawn = loop {
            let r = params.sizes.sample(&mut stream);
            match tilt {
                Some(t) if !t.takes(grid, r, stream.uniform()) => continue,
                _ => break r,
            }
        };
        let (r, k) = match code {
            Some(code) => {
                let k = code.encode(drawn);
                (code.value(k), k)
            }
            None => (drawn, 0),
        };
        let bits = stream.next_u64();
        let offset = [
            (bits >> 48) as u16,
            (bits >> 32) as u16,
            (bits >> 16) as u16,
        ];
        let centre = [0, 1, 2].map(|a| coordinate(lo[a], grid.h[a], offset[a]));
        if inside || fits_walls(grid, &centre, r) {
            emit(Draw {
                k: kept,
                r,
                code: k,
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
    insert_round(plan, params, None, 0, None)
}

/// [`insert`] with the radii snapped to the distribution's code, as the
/// candidate store draws them (tests).
#[cfg(test)]
pub(crate) fn insert_snapped(plan: &Plan, params: &InsertParams) -> Particles {
    let code = RadiusCode::of(params.sizes);
    insert_round(plan, params, code.as_ref(), 0, None)
}

/// Insertion round `round` over every local cell: each cell keeps the
/// particles `previous` holds in it (the earlier rounds, in order) and adds
/// its draws for the round after them, so a cell's rows stay in id order.
fn insert_round(
    plan: &Plan,
    params: &InsertParams,
    code: Option<&RadiusCode>,
    round: u32,
    previous: Option<&Particles>,
) -> Particles {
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
            if let Some(p) = previous {
                for i in p.cell(c) {
                    batch.position.push(p.position[i]);
                    if uniform.is_none() {
                        batch.radius.push(p.r(i));
                    }
                    batch.id.push(p.id[i]);
                    kept += 1;
                }
            }
            draw_cell_in_round(
                grid,
                params,
                code,
                lambda,
                cc,
                round,
                u64::from(kept),
                |d| {
                    batch.position.push(d.centre);
                    if uniform.is_none() {
                        batch.radius.push(d.r);
                    }
                    batch.id.push(particle_id(key, d.k));
                    kept += 1;
                },
            );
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

/// Most insertion rounds [`insert_at_least`] draws after the first. Each
/// round draws the deficit and a margin of several standard deviations, so
/// one is almost always enough; the bound only turns a cell that cannot
/// take more draws ([`MAX_PER_CELL`]) into an error instead of a loop.
pub const MAX_EXTRA_ROUNDS: u32 = 64;

/// Draws the first round ([`insert`]) and then, while the spheres drawn
/// hold less than `target` (a fixed-point fraction of the box, see
/// [`measure::fixed_of`]), one more round over every local cell at the
/// insertion fraction `round_fraction(round, drawn)` (`drawn`: the fixed
/// point volume so far). The volume is an exact global sum, so every rank
/// takes the same decisions, and round k of a cell comes from its own
/// stream for (seed, cell, k): the spheres do not depend on the split.
/// Returns the store and the number of extra rounds drawn; a scene that
/// the first round serves is drawn exactly as by [`insert`].
pub fn insert_at_least(
    plan: &Plan,
    params: &InsertParams,
    comm: &dyn Comm,
    target: u128,
    mut round_fraction: impl FnMut(u32, u128) -> f64,
) -> Result<(Particles, u32)> {
    let mut particles = insert(plan, params);
    let box_volume = plan.grid.volume();
    let mut round = 0;
    loop {
        let local = measure::local_volume(&particles, particles.owned(plan), |_| true, box_volume);
        let drawn = comm.sum_u128(local);
        if drawn >= target {
            return Ok((particles, round));
        }
        if round == MAX_EXTRA_ROUNDS {
            return Err(Error::TargetNotReached {
                target: measure::fraction_of(target),
                message: format!(
                    "insertion drew only {:.6} of the box in {} rounds (the cells are full)",
                    measure::fraction_of(drawn),
                    round + 1
                ),
            });
        }
        let more = InsertParams {
            insertion_fraction: round_fraction(round + 1, drawn),
            ..params.clone()
        };
        round += 1;
        particles = insert_round(plan, &more, None, round, Some(&particles));
    }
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

    /// The count read from the Poisson deviate alone is the count of kept
    /// draws, in every cell, and every kept draw fits the walls (the cells
    /// away from them skip the test): one radius and a distribution (the
    /// wall tilt drawing radii again), walls on some axes, a grid whose
    /// cells exceed a diameter.
    #[test]
    fn counts_without_drawing_are_the_kept_draws() {
        let mono = SizeDistribution::Mono(0.9);
        let poly = SizeDistribution::parse("uniform:0.3,1", None).unwrap();
        let grids = [
            CellGrid::new([1.0, -2.0, 0.0], [12.0, 8.0, 6.0], [false; 3], 2.0),
            CellGrid::new([0.0; 3], [9.0, 7.5, 10.0], [true, false, false], 2.0),
            CellGrid::new([0.0; 3], [9.0, 7.5, 10.0], [false, true, true], 2.5),
        ];
        let mut dropped = 0;
        for grid in &grids {
            for sizes in [&mono, &poly] {
                let params = InsertParams {
                    seed: 5,
                    sizes,
                    insertion_fraction: 3.0,
                };
                let code = RadiusCode::of(sizes);
                let lambda = params.mean_per_cell(grid);
                for k in 0..grid.cells() {
                    let c = grid.coords(k);
                    let mut kept = 0;
                    draw_cell(grid, &params, code.as_ref(), lambda, c, |d| {
                        assert!(fits_walls(grid, &d.centre, d.r));
                        kept += 1;
                    });
                    assert_eq!(count_cell(grid, &params, code.as_ref(), lambda, c), kept);
                    let mut stream = CellStream::new(5, salt::insert_round(0), k);
                    dropped += stream.poisson(lambda) - kept;
                }
            }
        }
        // The walls dropped some draws, so the counts were not all free.
        assert!(dropped > 0);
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

    /// An extra round keeps each cell's earlier particles first and draws
    /// its own, numbered after them, the same however the box is split.
    #[test]
    fn extra_rounds_do_not_depend_on_the_split() {
        let (grid, sizes) = setup(true);
        let params = InsertParams {
            seed: 11,
            sizes: &sizes,
            insertion_fraction: 0.7,
        };
        let round =
            |plan: &Plan| insert_round(plan, &params, None, 2, Some(&insert(plan, &params)));
        let plan = Plan::new(grid.clone(), 0, 1).unwrap();
        let (first, alone) = (insert(&plan, &params), round(&plan));
        assert!(alone.len() > first.len() + first.len() / 2);
        for c in 0..plan.local_cells() {
            let (old, new) = (first.cell(c), alone.cell(c));
            assert_eq!(
                first.id[old.clone()],
                alone.id[new.start..new.start + old.len()]
            );
            let key = grid.index(plan.coords_of_local(c));
            for (k, &id) in alone.id[new].iter().enumerate() {
                assert_eq!(id, particle_id(key, k as u64));
            }
        }
        let (mut ids, mut radii) = (Vec::new(), Vec::new());
        for r in 0..3 {
            let plan = Plan::new(grid.clone(), r, 3).unwrap();
            let part = round(&plan);
            let owned = part.owned(&plan);
            ids.extend_from_slice(&part.id[owned.clone()]);
            radii.extend(owned.map(|i| part.r(i)));
        }
        assert_eq!(ids, alone.id);
        assert_eq!(
            radii,
            (0..alone.len()).map(|i| alone.r(i)).collect::<Vec<_>>()
        );
    }

    /// Rounds are drawn until the volume reaches the target, and a scene
    /// whose cells cannot take more ends in an error, not a loop.
    #[test]
    fn insert_at_least_draws_rounds_until_the_target() {
        let (grid, sizes) = setup(true);
        let params = InsertParams {
            seed: 5,
            sizes: &sizes,
            insertion_fraction: 0.5,
        };
        let plan = Plan::new(grid, 0, 1).unwrap();
        let target = measure::fixed_of(1.6);
        let mut asked = Vec::new();
        let (p, rounds) =
            insert_at_least(&plan, &params, &crate::comm::Local, target, |k, drawn| {
                asked.push((k, drawn));
                0.4
            })
            .unwrap();
        assert!((3..=4).contains(&rounds), "{rounds} rounds");
        assert_eq!(asked.len() as u32, rounds);
        let volume =
            |p: &Particles| measure::local_volume(p, p.owned(&plan), |_| true, plan.grid.volume());
        assert!(volume(&p) >= target);
        for (n, &(k, drawn)) in asked.iter().enumerate() {
            assert_eq!(k as usize, n + 1);
            assert!(drawn < target);
        }
        // Already there: no round, the first round's store.
        let (q, none) =
            insert_at_least(&plan, &params, &crate::comm::Local, 1, |_, _| 1.0).unwrap();
        assert_eq!((none, &q), (0, &insert(&plan, &params)));
        let e =
            insert_at_least(&plan, &params, &crate::comm::Local, target, |_, _| 0.0).unwrap_err();
        assert!(e.to_string().contains("65 rounds"), "{e}");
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
