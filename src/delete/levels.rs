//! The conflict search of the deletion stages on levels of cells (see
//! [`crate::levels`]), for wide size distributions.
//!
//! With one grid of the largest diameter, a small candidate tests every
//! candidate of the 27 cells around it: hundreds to thousands when the size
//! ratio is wide. Here each candidate looks for conflicts in each level's
//! own cells within its own reach (its radius plus the level's largest), so
//! its cost does not grow with the size ratio. [`LevelSearch::new`] builds
//! nothing (and the deletion keeps the cell-major kernel of
//! [`super::neighbourhood`], bit for bit) when the choice is one level.
//!
//! Decisions are those of the single-grid kernel exactly: a separation is
//! taken in exact lattice units of the (coarse) plan grid, `h / 65536`, as
//! the difference of global lattice coordinates (cell coordinate times 65536
//! plus the offset), folded to the image the single-grid kernel would see,
//! then scaled by the lattice step: the same integer and the same f64
//! operations, so the same bits, from either side of a pair and on any rank.
//!
//! The conflicts of a candidate come in (level, level cell, row) order,
//! which is not the same on every rank (rows are local). Every rule of the
//! deletion algorithms is a function of the conflict *set* (counts, any,
//! all), so that does not matter; a rule that needs an order must sort.

use super::neighbourhood::{Conflicts, Neighbourhood};
use super::Context;
use crate::candidates::Candidates;
use crate::comm::Comm;
use crate::insert::{particle_id, OFFSET_BITS};
use crate::levels::{Index, Levels};
use crate::particles::CellRows;
use crate::plan::Plan;
use rayon::prelude::*;

/// One lattice unit in cell edges.
const UNIT: f64 = (1u64 << OFFSET_BITS) as f64;

/// Bytes per held candidate the level search holds: the index, the global
/// lattice coordinates (3 x 4), the radius and the id in level order.
pub const BYTES_PER_CANDIDATE: f64 = Index::BYTES_PER_POINT + 12.0 + 8.0 + 8.0;

/// The candidates of one rank sorted by level cells, with what the exact
/// test reads copied in level order.
#[derive(Debug)]
pub struct LevelSearch {
    levels: Levels,
    index: Index,
    /// Largest radius of each level.
    uppers: Vec<f64>,
    /// Global lattice coordinates (units of the plan grid's `h / 65536`).
    x: [Vec<i32>; 3],
    r: Vec<f64>,
    id: Vec<u64>,
    /// Period in lattice units of each axis the single-grid kernel wraps
    /// (periodic, more than one cell), and half of it; zero and infinite
    /// otherwise (no fold).
    period: [f64; 3],
    half: [f64; 3],
}

/// The levels the deletion of `store` would use (global counts: the same on
/// every rank). Collective.
pub fn choose(plan: &Plan, comm: &dyn Comm, store: &Candidates) -> Levels {
    match store.radius.coded() {
        None => Levels::single(store.radius.uniform().expect("one radius")),
        Some(radii) => {
            let owned = store.owned(plan).map(|i| radii.get(i));
            Levels::for_radii(comm, plan.grid.volume(), owned, None)
        }
    }
}

impl LevelSearch {
    /// The level search over every held candidate of `store` (owned and
    /// halo), or `None` when one level is the better choice (or the grid
    /// is one the lattice coordinates do not cover). Collective.
    pub fn new(plan: &Plan, comm: &dyn Comm, store: &Candidates) -> crate::Result<Option<Self>> {
        let levels = choose(plan, comm, store);
        let g = &plan.grid;
        // Global lattice coordinates in an i32.
        let fits =
            g.n.iter()
                .all(|&n| (n as f64 + 1.0) * UNIT < i32::MAX as f64);
        if levels.is_single() || !fits {
            return Ok(None);
        }
        Self::with_levels(plan, store, levels).map(Some)
    }

    /// The search with the given levels (more than one).
    pub fn with_levels(plan: &Plan, store: &Candidates, levels: Levels) -> crate::Result<Self> {
        let Some(radii) = store.radius.coded() else {
            unreachable!("levels need per-particle radii");
        };
        let g = &plan.grid;
        let n = store.len();
        let cells = plan.local_cells();
        let what = "deletion conflict search (levels)";
        let mut index = Index::default();
        {
            // The f64 centres, only while the index is built.
            let mut pos = crate::error::try_filled(n, [0.0; 3], what)?;
            fill_by_cell(store, cells, &mut pos, |c, i| store.centre(plan, c, i));
            // Cells of half the level's largest diameter where the memory
            // allows (at most two cells per held candidate): a query's
            // window of cells hugs its reach more closely.
            let cells_at = |f: f64| -> f64 {
                (0..levels.len())
                    .map(|l| levels.grid(l, g, f).cells() as f64)
                    .sum()
            };
            let f = if cells_at(0.5) <= 2.0 * n as f64 {
                0.5
            } else {
                1.0
            };
            let grids = (0..levels.len()).map(|l| levels.grid(l, g, f)).collect();
            index.build(&levels, grids, &pos, |i| radii.get(i))?;
        }
        // Cell of each row, for the copies in level order.
        let mut cell_of = crate::error::try_filled(n, 0u32, what)?;
        fill_by_cell(store, cells, &mut cell_of, |c, _| c as u32);
        let order = &index.order;
        let mut x = [
            crate::error::try_filled(n, 0i32, what)?,
            crate::error::try_filled(n, 0i32, what)?,
            crate::error::try_filled(n, 0i32, what)?,
        ];
        let mut r = crate::error::try_filled(n, 0.0f64, what)?;
        let mut id = crate::error::try_filled(n, 0u64, what)?;
        let [x0, x1, x2] = &mut x;
        (x0, x1, x2, &mut r, &mut id)
            .into_par_iter()
            .enumerate()
            .with_min_len(4096)
            .for_each(|(k, (x0, x1, x2, r, id))| {
                let i = order[k] as usize;
                let c = cell_of[i] as usize;
                let l = lattice(plan, store, c, i);
                (*x0, *x1, *x2) = (l[0] as i32, l[1] as i32, l[2] as i32);
                *r = radii.get(i);
                *id = store.id(plan, c, i);
            });
        let mut period = [0.0; 3];
        let mut half = [f64::INFINITY; 3];
        for a in 0..3 {
            // As the single-grid kernel: a periodic axis of one cell has no
            // image, one of two or more cells the nearest one.
            if g.periodic[a] && g.n[a] > 1 {
                period[a] = g.n[a] as f64 * UNIT;
                half[a] = 0.5 * period[a];
            }
        }
        let uppers = (0..levels.len()).map(|l| levels.upper(l)).collect();
        Ok(LevelSearch {
            levels,
            index,
            uppers,
            x,
            r,
            id,
            period,
            half,
        })
    }

    /// The levels searched.
    pub fn levels(&self) -> &Levels {
        &self.levels
    }

    /// The conflicts of row `i` of local cell `c` among the rows for which
    /// `include` holds: the candidates it overlaps by more than the
    /// threshold (never itself).
    #[inline]
    pub fn conflicts<'a>(
        &'a self,
        nb: &'a mut Neighbourhood,
        ctx: &Context,
        c: usize,
        i: usize,
        include: impl Fn(usize) -> bool,
    ) -> Conflicts<'a> {
        let (plan, store, reach) = (ctx.plan, ctx.store, &ctx.reach);
        let Some(radii) = store.radius.coded() else {
            unreachable!("levels need per-particle radii");
        };
        let xi = lattice(plan, store, c, i);
        let p = store.centre(plan, c, i);
        let ri = radii.get(i);
        let t = reach.threshold;
        let step = reach.step;
        let (runs, hits) = nb.level_scratch();
        hits.clear();
        let order = &self.index.order;
        for (l, &upper) in self.uppers.iter().enumerate() {
            runs.clear();
            let fold = self.index.runs(l, &p, ri + upper, runs);
            for &(lo, hi) in runs.iter() {
                let mut hit = |k: usize| {
                    let j = order[k] as usize;
                    if j != i && include(j) {
                        hits.push(k as u32);
                    }
                };
                if fold {
                    self.scan::<true>(lo..hi, &xi, ri, t, &step, &mut hit);
                } else {
                    self.scan::<false>(lo..hi, &xi, ri, t, &step, &mut hit);
                }
            }
        }
        Conflicts::new(order, &self.id, hits)
    }

    /// Calls `hit(k)` for every entry `k` of `run` (level order) within
    /// the conflict limit of a candidate at lattice coordinates `xi` of
    /// radius `ri`: the exact test of the single-grid kernel (the nearest
    /// image taken when `FOLD`).
    #[inline(always)]
    fn scan<const FOLD: bool>(
        &self,
        run: std::ops::Range<usize>,
        xi: &[f64; 3],
        ri: f64,
        t: f64,
        step: &[f64; 3],
        mut hit: impl FnMut(usize),
    ) {
        let (x0, x1, x2) = (
            &self.x[0][run.clone()],
            &self.x[1][run.clone()],
            &self.x[2][run.clone()],
        );
        let r = &self.r[run.clone()];
        let axis = |a: usize, x: i32| {
            let mut d = x as f64 - xi[a];
            if FOLD {
                // The nearest image, in exact integers.
                d -= self.period[a] * (d > self.half[a]) as u8 as f64;
                d += self.period[a] * (d < -self.half[a]) as u8 as f64;
            }
            d * step[a]
        };
        for (k, (((&a, &b), &c), &rj)) in x0.iter().zip(x1).zip(x2).zip(r).enumerate() {
            let (dx, dy, dz) = (axis(0, a), axis(1, b), axis(2, c));
            let d2 = dx * dx + dy * dy + dz * dz;
            let lim = ri + rj - t * ri.min(rj);
            if d2 < lim * lim {
                hit(run.start + k);
            }
        }
    }
}

/// The global lattice coordinates of row `i` of local cell `c` (exact
/// integers in f64).
#[inline]
fn lattice(plan: &Plan, store: &Candidates, c: usize, i: usize) -> [f64; 3] {
    let cc = plan.coords_of_local(c);
    [0, 1, 2].map(|a| cc[a] as f64 * UNIT + store.offset[a][i] as f64)
}

/// `out[i] = f(c, i)` for every row `i` of every local cell `c`, in
/// parallel by cells.
fn fill_by_cell<T: Send>(
    store: &Candidates,
    cells: usize,
    out: &mut [T],
    f: impl Fn(usize, usize) -> T + Sync,
) {
    let mut parts = Vec::with_capacity(cells);
    let mut rest = out;
    for c in 0..cells {
        let (head, tail) = std::mem::take(&mut rest).split_at_mut(store.cell(c).len());
        parts.push((c, head));
        rest = tail;
    }
    parts
        .into_par_iter()
        .with_min_len(64)
        .for_each(|(c, part)| {
            for (v, i) in part.iter_mut().zip(store.cell(c)) {
                *v = f(c, i);
            }
        });
}

/// The id of row `i` of local cell `c` (as [`Candidates::id`]).
#[inline]
pub fn id_of(plan: &Plan, store: &Candidates, c: usize, i: usize) -> u64 {
    let g = plan.grid.index(plan.coords_of_local(c));
    particle_id(g, (i - store.cell_start[c] as usize) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Local;
    use crate::delete::{Context, Search};
    use crate::grid::CellGrid;
    use crate::insert::InsertParams;
    use crate::psd::SizeDistribution;

    /// The sorted conflicts of every selected row of every local cell.
    fn conflict_sets(
        ctx: &Context,
        include: impl Fn(usize) -> bool + Sync,
    ) -> Vec<Option<Vec<(usize, u64)>>> {
        let mut out = vec![None; ctx.store.len()];
        let mut nb = Neighbourhood::default();
        for c in 0..ctx.plan.local_cells() {
            ctx.visit_cell(
                &mut nb,
                c,
                Search::Gathered,
                &include,
                &include,
                |i, id, conflicts| {
                    assert_eq!(id, ctx.id(i));
                    let mut v: Vec<(usize, u64)> = conflicts.iter().collect();
                    v.sort_unstable();
                    out[i] = Some(v);
                },
            );
        }
        out
    }

    /// The level search finds exactly the conflicts of the single-grid
    /// kernel, on a lognormal distribution of size ratio ~30, with walls,
    /// periodic axes of one, two and more cells, on a lone rank and on
    /// ranks with halos, with and without a tolerated overlap, for every
    /// candidate and among a subset.
    #[test]
    fn level_search_finds_the_conflicts_of_the_single_grid_kernel() {
        let sizes = SizeDistribution::parse("lognormal:0.05,0.6", None).unwrap();
        let d = 2.0 * sizes.r_max();
        let boxes = [
            ([6.0, 3.0, 3.0], [false; 3]),
            ([6.0, 2.5, 2.5], [true; 3]),
            ([2.3, 6.0, 1.2], [true, false, true]),
        ];
        let mut multi = 0;
        for (len, periodic) in boxes {
            let grid = CellGrid::new([0.5, -1.0, 0.0], len, periodic, d);
            let params = InsertParams {
                seed: 5,
                sizes: &sizes,
                insertion_fraction: 0.6,
            };
            for (rank, ranks) in [(0, 1), (1, 3), (2, 3)] {
                let plan = Plan::new(grid.clone(), rank, ranks).unwrap();
                let store = crate::candidates::insert(&plan, &params).unwrap();
                let radii: Vec<f64> = (0..store.len()).map(|i| store.r(i)).collect();
                let r_max = radii.iter().copied().fold(0.0, f64::max);
                let r_min = radii.iter().copied().fold(f64::INFINITY, f64::min);
                let counts = crate::levels::class_counts(r_max, r_min, radii.iter().copied());
                let dense: Vec<u64> = counts.iter().map(|&c| 10 * c).collect();
                let choices = [
                    Levels::choose(r_max, &counts, grid.volume()),
                    Levels::choose(r_max, &dense, grid.volume()),
                    Levels::choose(r_max, &[760, 0, 0, 379_000], 8000.0),
                ];
                for threshold in [0.0, 0.2] {
                    let single = Context::single(&plan, &store, &Local, threshold, 1);
                    let subset = |i: usize| i % 3 != 1;
                    let want_all = conflict_sets(&single, |_| true);
                    let want_some = conflict_sets(&single, subset);
                    assert!(want_all.iter().flatten().map(|v| v.len()).sum::<usize>() > 100);
                    for levels in choices.iter().filter(|l| !l.is_single()) {
                        multi += 1;
                        let search = LevelSearch::with_levels(&plan, &store, levels.clone());
                        let ctx = Context::single(&plan, &store, &Local, threshold, 1)
                            .with_search(Some(search.unwrap()));
                        let what = format!("{len:?} {periodic:?} rank {rank}/{ranks} {levels:?}");
                        assert!(conflict_sets(&ctx, |_| true) == want_all, "{what}");
                        assert!(conflict_sets(&ctx, subset) == want_some, "{what}, subset");
                    }
                }
            }
        }
        assert!(multi >= 18, "only {multi} multi-level cases");
    }
}
