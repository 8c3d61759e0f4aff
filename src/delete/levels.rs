//! The conflict search of the deletion stages on levels of cells (see
//! [`crate::levels`]), for wide size distributions.
//!
//! With one grid of the largest diameter, a small candidate tests every
//! candidate of the 27 cells around it: hundreds to thousands when the size
//! ratio is wide. Here the rows of each cell of that grid are ordered by
//! level and, within a level, by sub-cell: the cell split into `s x s x s`
//! sub-cells of about the level's largest radius. A candidate then looks,
//! level by level, only at the sub-cells within its own reach (its radius
//! plus the level's largest), so its cost does not grow with the size
//! ratio. [`LevelSearch::new`] builds nothing (and the deletion keeps the
//! cell-major kernel of [`super::neighbourhood`], bit for bit) when the
//! choice is one level.
//!
//! Nothing of the store is copied: the search holds one row number per
//! held candidate (16 bits while no cell holds more than 65 536 rows) and
//! the sub-cells' first rows, at most [`STARTS_PER_CANDIDATE`] per held
//! candidate (the splits are coarsened until they fit). So it costs about
//! [`BYTES_PER_CANDIDATE`] beside the store's 8, where a copy in level
//! order cost 52 and did not fit at 10^8.
//!
//! Decisions are those of the single-grid kernel exactly: the same cells
//! at the same image offsets ([`super::neighbourhood::axis_neighbours`]),
//! and each separation taken as the same integer of lattice units (`h /
//! 65536`) relative to the candidate's cell, scaled by the lattice step:
//! the same f64 operations, so the same bits, from either side of a pair
//! and on any rank. The sub-cells only skip rows beyond reach. Their splits
//! may differ between ranks: they change which rows are tested, never a
//! decision.
//!
//! The conflicts of a candidate come in (level, cell, sub-cell) order,
//! which is not the same on every rank (rows are local). Every rule of the
//! deletion algorithms is a function of the conflict *set* (counts, any,
//! all), so that does not matter; a rule that needs an order must sort.

use super::neighbourhood::{axis_neighbours, Conflicts, Neighbourhood};
use super::Context;
use crate::candidates::Candidates;
use crate::comm::Comm;
use crate::insert::{particle_id, OFFSET_BITS};
use crate::levels::Levels;
use crate::particles::CellRows;
use crate::plan::Plan;
use crate::scene::Algorithm;
use rayon::prelude::*;

/// One lattice unit in cell edges.
const UNIT: f64 = (1u64 << OFFSET_BITS) as f64;

/// Most sub-cell starts per held candidate (each of 16 bits, or 32 in
/// cells of more than 65 536 rows).
pub const STARTS_PER_CANDIDATE: f64 = 0.125;

/// Most sub-cells along an axis of a cell, whatever the memory allows.
const MOST_SPLIT: usize = 16;

/// Bytes per held candidate the level search holds at most, while no cell
/// holds more than 65 536 rows: a 16-bit row and its share of the starts.
pub const BYTES_PER_CANDIDATE: f64 = 2.0 * (1.0 + STARTS_PER_CANDIDATE);

/// [`BYTES_PER_CANDIDATE`] for cells of up to `rows` rows (32-bit rows
/// and starts beyond 65 536).
pub fn bytes_per_candidate(rows: f64) -> f64 {
    if rows <= NARROW_ROWS as f64 {
        BYTES_PER_CANDIDATE
    } else {
        2.0 * BYTES_PER_CANDIDATE
    }
}

/// Most rows of a cell that 16-bit rows and starts cover.
const NARROW_ROWS: usize = 1 << 16;

/// A row number within its cell (16 or 32 bits).
trait Row: Copy + Send + Sync + Default {
    fn new(v: usize) -> Self;
    fn get(self) -> usize;
}

/// [`Row`] for an unsigned integer type (the conversions are plain casts:
/// the rows of a cell fit the type chosen for it).
macro_rules! row {
    ($t:ty) => {
        impl Row for $t {
            #[inline(always)]
            fn new(v: usize) -> Self {
                v as $t
            }
            #[inline(always)]
            fn get(self) -> usize {
                self as usize
            }
        }
    };
}

row!(u16);
row!(u32);

/// The held rows of every cell in (level, sub-cell) order.
#[derive(Debug)]
struct CellOrder<T> {
    /// `cell_start[c] + rows[k]` is the k-th row of cell `c` in that order
    /// (`k` counted from `cell_start[c]`).
    rows: Vec<T>,
    /// `starts[c * stride + first[l] + j]` is the position (from
    /// `cell_start[c]`) of the first row of sub-cell `j` of level `l` in
    /// cell `c`; the last of a cell's `stride` entries is its row count.
    starts: Vec<T>,
}

#[derive(Debug)]
enum Order {
    Narrow(CellOrder<u16>),
    Wide(CellOrder<u32>),
}

/// The held candidates of one rank ordered by level and sub-cell within
/// each cell of the plan grid.
#[derive(Debug)]
pub struct LevelSearch {
    levels: Levels,
    /// Largest radius of each level.
    uppers: Vec<f64>,
    /// Sub-cells along each axis of a cell, for each level.
    split: Vec<[usize; 3]>,
    /// First start entry of each level in a cell's block of starts.
    first: Vec<usize>,
    /// Start entries per cell: every level's sub-cells, and one more.
    stride: usize,
    order: Order,
}

/// The least modelled gain ([`Levels::gain`], the single grid's cost over
/// the levels') for which `algorithm` searches on levels. Algorithm 1
/// slides one gather along each row of cells for all of a cell's searches,
/// a kernel several times cheaper per tested pair than the level search's:
/// measured on one thread, `--psd lognormal:0.000910,0.25 --box
/// 0.15,0.15,0.15` (gain 3.0) deleted in 3.1 s on the single grid and 12.1
/// s on levels, `discrete:0.1@0.998,1.0@0.002 --box 20,20,20` (gain 104) in
/// 29.1 and 6.5 s, `lognormal:0.05,0.6 --box 6,6,6` (gain 39) in 4.6 and
/// 1.4 s: even at a gain of about 12-16. Algorithm 2 gathers per cell and gained on
/// levels at 3.0 too (52.5 s against 32.4 s); priority was not measured
/// apart and keeps the levels whenever they are chosen.
pub fn least_gain(algorithm: Algorithm) -> f64 {
    match algorithm {
        Algorithm::Greedy => 16.0,
        _ => 0.0,
    }
}

/// The levels the deletion of `store` would use, the single grid unless
/// they gain at least `least` (global counts: the same on every rank).
/// Collective.
pub fn choose(plan: &Plan, comm: &dyn Comm, store: &Candidates, least: f64) -> Levels {
    match store.radius.coded() {
        None => Levels::single(store.radius.uniform().expect("one radius")),
        Some(radii) => {
            let owned = store.owned(plan).map(|i| radii.get(i));
            Levels::for_radii_gaining(comm, plan.grid.volume(), owned, None, least)
        }
    }
}

/// Most rows of a held cell of `store`.
pub fn most_rows(store: &Candidates) -> usize {
    store
        .cell_start
        .windows(2)
        .map(|w| (w[1] - w[0]) as usize)
        .max()
        .unwrap_or(0)
}

impl LevelSearch {
    /// The level search over every held candidate of `store` (owned and
    /// halo), or `None` when one level is the better choice or the levels
    /// gain less than `least` ([`least_gain`]). Collective.
    pub fn new(
        plan: &Plan,
        comm: &dyn Comm,
        store: &Candidates,
        least: f64,
    ) -> crate::Result<Option<Self>> {
        let levels = choose(plan, comm, store, least);
        if levels.is_single() {
            return Ok(None);
        }
        Self::with_levels(plan, store, levels).map(Some)
    }

    /// The search with the given levels (more than one).
    pub fn with_levels(plan: &Plan, store: &Candidates, levels: Levels) -> crate::Result<Self> {
        let wide = most_rows(store) > NARROW_ROWS;
        Self::build(plan, store, levels, STARTS_PER_CANDIDATE, wide)
    }

    /// The search with at most `starts_per_candidate` sub-cell starts per
    /// held candidate, in 32-bit rows when `wide`.
    fn build(
        plan: &Plan,
        store: &Candidates,
        levels: Levels,
        starts_per_candidate: f64,
        wide: bool,
    ) -> crate::Result<Self> {
        let cells = plan.local_cells();
        let uppers: Vec<f64> = (0..levels.len()).map(|l| levels.upper(l)).collect();
        let room = (starts_per_candidate * store.len() as f64 / cells.max(1) as f64) as usize;
        let split = splits(&plan.grid.h, &uppers, room);
        let mut first = Vec::with_capacity(split.len());
        let mut stride = 0;
        for s in &split {
            first.push(stride);
            stride += s.iter().product::<usize>();
        }
        stride += 1;
        let mut search = LevelSearch {
            levels,
            uppers,
            split,
            first,
            stride,
            order: Order::Narrow(CellOrder {
                rows: Vec::new(),
                starts: Vec::new(),
            }),
        };
        search.order = if wide {
            Order::Wide(search.order_cells(plan, store)?)
        } else {
            Order::Narrow(search.order_cells(plan, store)?)
        };
        Ok(search)
    }

    /// The levels searched.
    pub fn levels(&self) -> &Levels {
        &self.levels
    }

    /// Sub-cell `j` of level `l` of a row at offsets `o` in its cell.
    #[inline(always)]
    fn key(&self, order: &[usize; 3], l: usize, o: [u16; 3]) -> usize {
        let s = &self.split[l];
        let k = |a: usize| (o[a] as usize * s[a]) >> OFFSET_BITS;
        let [a, b, d] = *order;
        self.first[l] + (k(a) * s[b] + k(b)) * s[d] + k(d)
    }

    /// Every held cell's rows by (level, sub-cell), each sub-cell in row
    /// order: a counting sort per cell, blocks of cells in parallel.
    fn order_cells<T: Row>(&self, plan: &Plan, store: &Candidates) -> crate::Result<CellOrder<T>> {
        let Some(radii) = store.radius.coded() else {
            unreachable!("levels need per-particle radii");
        };
        let what = "deletion conflict search (levels)";
        let cells = plan.local_cells();
        let mut rows = crate::error::try_filled(store.len(), T::default(), what)?;
        let mut starts = crate::error::try_filled(cells * self.stride, T::default(), what)?;
        const BLOCK: usize = 256;
        let mut parts = Vec::with_capacity(cells.div_ceil(BLOCK));
        let mut rest = rows.as_mut_slice();
        for b in (0..cells).step_by(BLOCK) {
            let end = (b + BLOCK).min(cells);
            let len = (store.cell_start[end] - store.cell_start[b]) as usize;
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
            parts.push(head);
            rest = tail;
        }
        let order = plan.grid.order;
        parts
            .into_par_iter()
            .zip(starts.par_chunks_mut(BLOCK * self.stride))
            .enumerate()
            .for_each_init(
                || (Vec::new(), Vec::new()),
                |(keys, at): &mut (Vec<u32>, Vec<usize>), (b, (part, starts))| {
                    let first_cell = b * BLOCK;
                    let base = store.cell_start[first_cell] as usize;
                    for (c, st) in (first_cell..).zip(starts.chunks_mut(self.stride)) {
                        let cell = store.cell(c);
                        keys.clear();
                        at.clear();
                        at.resize(self.stride, 0);
                        for i in cell.clone() {
                            let l = self.levels.level_of(radii.get(i));
                            let o = [0, 1, 2].map(|a| store.offset[a][i]);
                            let key = self.key(&order, l, o);
                            keys.push(key as u32);
                            at[key] += 1;
                        }
                        // Counts to starts.
                        let mut sum = 0;
                        for (s, n) in st.iter_mut().zip(at.iter_mut()) {
                            *s = T::new(sum);
                            let count = *n;
                            *n = sum;
                            sum += count;
                        }
                        let out = &mut part[cell.start - base..cell.end - base];
                        for (k, &key) in keys.iter().enumerate() {
                            out[at[key as usize]] = T::new(k);
                            at[key as usize] += 1;
                        }
                    }
                },
            );
        Ok(CellOrder { rows, starts })
    }

    /// The conflicts of row `i` of local cell `c` among the rows for which
    /// `include` holds: the candidates it overlaps by more than the
    /// threshold (never itself).
    #[inline]
    pub fn conflicts<'a>(
        &self,
        nb: &'a mut Neighbourhood,
        ctx: &Context,
        c: usize,
        i: usize,
        include: impl Fn(usize) -> bool,
    ) -> Conflicts<'a> {
        let (rows, ids) = nb.level_scratch();
        rows.clear();
        ids.clear();
        let mut hit = |row: usize, id: u64| {
            if row != i && include(row) {
                rows.push(row as u32);
                ids.push(id);
            }
        };
        match &self.order {
            Order::Narrow(order) => self.search(order, ctx, c, i, &mut hit),
            Order::Wide(order) => self.search(order, ctx, c, i, &mut hit),
        }
        Conflicts::listed(rows, ids)
    }

    /// Calls `hit(row, id)` for every held row within the conflict limit
    /// of row `i` of local cell `c` (itself included): the exact test of
    /// the single-grid kernel, on the sub-cells within reach.
    #[inline(always)]
    fn search<T: Row>(
        &self,
        order: &CellOrder<T>,
        ctx: &Context,
        c: usize,
        i: usize,
        hit: &mut impl FnMut(usize, u64),
    ) {
        let (plan, store, reach) = (ctx.plan, ctx.store, &ctx.reach);
        let Some(radii) = store.radius.coded() else {
            unreachable!("levels need per-particle radii");
        };
        let g = &plan.grid;
        let [a, b, d] = g.order;
        let cc = plan.coords_of_local(c);
        let xi = [0, 1, 2].map(|ax| store.offset[ax][i] as f64);
        let ri = radii.get(i);
        let (t, step) = (reach.threshold, reach.step);
        let neighbours = [a, b, d].map(|ax| axis_neighbours(plan, ax, cc[ax]));
        for (l, &upper) in self.uppers.iter().enumerate() {
            let s = &self.split[l];
            // Along each axis, the neighbouring cells the reach meets and
            // the sub-cells met in each, in lattice units relative to the
            // candidate's cell (two units of margin for the rounding).
            let spans: [_; 3] = std::array::from_fn(|k| {
                let ax = [a, b, d][k];
                let half = (ri + upper) / step[ax] + 2.0;
                let (lo, hi) = (xi[ax] - half, xi[ax] + half);
                let (cells, len) = &neighbours[k];
                let mut out = [(0usize, 0i64, 0usize, 0usize); 3];
                let mut n = 0;
                for &(x, o) in &cells[..*len] {
                    let at = o as f64 * UNIT;
                    let (from, to) = (lo - at, hi - at);
                    if to < 0.0 || from >= UNIT {
                        continue;
                    }
                    // Exact: the sub-cell of a row is `offset * s / UNIT`
                    // rounded down, and UNIT is a power of two.
                    let sub = |v: f64| ((v.max(0.0) * s[ax] as f64 / UNIT) as usize).min(s[ax] - 1);
                    out[n] = (x, o, sub(from), sub(to));
                    n += 1;
                }
                (out, n)
            });
            let [(sa, na), (sb, nb), (sd, nd)] = &spans;
            for &(xa, oa, a0, a1) in &sa[..*na] {
                let Some(slot) = plan.slot_of(xa) else {
                    continue;
                };
                for &(xb, ob, b0, b1) in &sb[..*nb] {
                    let line = (slot * g.n[b] + xb) * g.n[d];
                    let key = (xa as u64 * g.n[b] as u64 + xb as u64) * g.n[d] as u64;
                    for &(xd, od, d0, d1) in &sd[..*nd] {
                        let cell = line + xd;
                        let base = store.cell_start[cell] as usize;
                        let st = &order.starts[cell * self.stride + self.first[l]..];
                        let mut image = [0.0; 3];
                        image[a] = oa as f64 * UNIT;
                        image[b] = ob as f64 * UNIT;
                        image[d] = od as f64 * UNIT;
                        let id0 = particle_id(key + xd as u64, 0);
                        for ka in a0..=a1 {
                            for kb in b0..=b1 {
                                let j = (ka * s[b] + kb) * s[d];
                                let run = st[j + d0].get()..st[j + d1 + 1].get();
                                for &q in &order.rows[base + run.start..base + run.end] {
                                    let q = q.get();
                                    let row = base + q;
                                    let axis = |ax: usize| {
                                        let x = image[ax] + store.offset[ax][row] as f64;
                                        (x - xi[ax]) * step[ax]
                                    };
                                    let (dx, dy, dz) = (axis(0), axis(1), axis(2));
                                    let d2 = dx * dx + dy * dy + dz * dz;
                                    let rj = radii.get(row);
                                    let lim = ri + rj - t * ri.min(rj);
                                    if d2 < lim * lim {
                                        hit(row, id0 + q as u64);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The sub-cells along each axis of a cell of edges `h` for levels of
/// largest radii `uppers`: sub-cells of about the level's largest radius
/// (at most [`MOST_SPLIT`] along an axis), coarsened, the level with the
/// most sub-cells first, until all levels' sub-cells and one more fit in
/// `room` starts per cell (down to one sub-cell per level).
fn splits(h: &[f64; 3], uppers: &[f64], room: usize) -> Vec<[usize; 3]> {
    let mut split: Vec<[usize; 3]> = uppers
        .iter()
        .map(|&u| h.map(|h| ((h / u) as usize).clamp(1, MOST_SPLIT)))
        .collect();
    let total = |s: &[[usize; 3]]| 1 + s.iter().map(|s| s.iter().product::<usize>()).sum::<usize>();
    while total(&split) > room.max(1 + uppers.len()) {
        let l = (0..split.len())
            .max_by_key(|&l| (split[l].iter().product::<usize>(), l))
            .unwrap();
        let most = *split[l].iter().max().unwrap();
        for s in &mut split[l] {
            *s = (*s).min(most - 1).max(1);
        }
    }
    split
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
        let mut split_cells = 0;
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
                    // The run's splits, the finest the test store allows,
                    // one sub-cell per level; 16- and 32-bit rows.
                    let builds = [(STARTS_PER_CANDIDATE, false), (64.0, false), (0.0, true)];
                    for levels in choices.iter().filter(|l| !l.is_single()) {
                        for (room, wide) in builds {
                            multi += 1;
                            let search =
                                LevelSearch::build(&plan, &store, levels.clone(), room, wide)
                                    .unwrap();
                            let most = search.split.iter().map(|s| s.iter().product::<usize>());
                            split_cells = split_cells.max(most.max().unwrap());
                            let what = format!(
                                "{len:?} {periodic:?} rank {rank}/{ranks} {levels:?} {:?}",
                                search.split
                            );
                            let ctx = Context::single(&plan, &store, &Local, threshold, 1)
                                .with_search(Some(search));
                            assert!(conflict_sets(&ctx, |_| true) == want_all, "{what}");
                            assert!(conflict_sets(&ctx, subset) == want_some, "{what}, subset");
                        }
                    }
                }
            }
        }
        assert!(multi >= 54, "only {multi} multi-level cases");
        assert!(
            split_cells >= 64,
            "sub-cells of at most {split_cells} in a cell"
        );
    }
}
