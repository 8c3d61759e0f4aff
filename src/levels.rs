//! Levels of cells for wide size distributions (after Ogarko & Luding 2012,
//! and LAMMPS' `neighbor multi`): the spheres are split into size classes,
//! each level of classes has its own cell grid with an edge of its own
//! largest diameter, and a sphere looks for its neighbours of each level in
//! that level's cells within its own reach. A fine sphere then scans a few
//! fine cells and a few coarse ones instead of 27 cells of the largest
//! diameter, so its cost does not grow with the size ratio. With one size
//! (or a narrow distribution) the choice is one level: the single grid.
//!
//! This module owns what every stage shares: the classes and the choice of
//! levels ([`Levels`], the same on every rank: it is made from global
//! counts), and an index of a set of held points by level cells ([`Index`]:
//! a counting sort into (level, cell) order, with the cells of the planes
//! held here only) whose neighbourhood runs come in ascending global cell
//! order. (Within a cell the points keep the caller's order, which differs
//! between ranks: a sum that must not depend on the rank count orders its
//! terms itself, for instance by id.)

use crate::grid::CellGrid;

/// Largest number of size classes (radii down to `r_max / 2^63`).
const MAX_CLASSES: usize = 64;

/// The size class of radius `r` when the largest is `r_max`: class `k`
/// holds the radii in `(r_max / 2^(k+1), r_max / 2^k]` (exact halvings, so
/// the class is the same bits everywhere).
pub fn class_of(r_max: f64, r: f64) -> usize {
    let mut k = 0;
    let mut upper = r_max;
    while k + 1 < MAX_CLASSES && r <= 0.5 * upper {
        upper *= 0.5;
        k += 1;
    }
    k
}

/// The number of radii of each class among `radii` (local: the caller sums
/// them over the ranks). As long as the class of `r_min`, plus one.
pub fn class_counts(r_max: f64, r_min: f64, radii: impl Iterator<Item = f64>) -> Vec<u64> {
    let mut counts = vec![0u64; class_of(r_max, r_min) + 1];
    for r in radii {
        let k = class_of(r_max, r).min(counts.len() - 1);
        counts[k] += 1;
    }
    counts
}

/// Relative cost of one neighbourhood run (a row of cells of a level),
/// against one tested candidate: the cost model of [`Levels::choose`].
const COST_RUN: f64 = 4.0;
/// Relative cost of one cell of a level grid per pass (its count and start).
const COST_CELL: f64 = 0.5;
/// Relative cost per sphere of building the index at all (a counting sort
/// and copies of the centres; the single grid needs none of it).
const COST_INDEX: f64 = 40.0;
/// Most cells all levels may have, per sphere (four bytes of start each).
const CELLS_PER_SPHERE: f64 = 4.0;

/// The levels of a distribution: consecutive groups of size classes, the
/// largest first. The same on every rank.
#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    /// Largest radius of every class (`r_max / 2^k`).
    r_max: f64,
    /// First (largest) class of each level, ascending.
    first: Vec<usize>,
}

impl Levels {
    /// One level: the single grid of the largest diameter.
    pub fn single(r_max: f64) -> Self {
        Levels {
            r_max,
            first: vec![0],
        }
    }

    /// Number of levels.
    pub fn len(&self) -> usize {
        self.first.len()
    }

    /// True when there is only the single grid.
    pub fn is_single(&self) -> bool {
        self.first.len() == 1
    }

    /// Never empty.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Largest radius level `l` may hold.
    pub fn upper(&self, l: usize) -> f64 {
        self.r_max * 0.5f64.powi(self.first[l] as i32)
    }

    /// The level of radius `r`.
    #[inline]
    pub fn level_of(&self, r: f64) -> usize {
        let k = class_of(self.r_max, r);
        self.first.iter().rposition(|&f| f <= k).unwrap_or(0)
    }

    /// The levels for the global class counts `counts` (of
    /// [`class_counts`], summed over the ranks) in a box of volume
    /// `volume`: adjacent levels are merged while the modelled cost of a
    /// force pass falls (tested candidates, runs of cells, cells, and the
    /// index itself when there is more than one level), and while the
    /// cells would need more than [`CELLS_PER_SPHERE`] per sphere.
    pub fn choose(r_max: f64, counts: &[u64], volume: f64) -> Self {
        let mut levels = Levels {
            r_max,
            first: (0..counts.len())
                .filter(|&k| counts[k] > 0 || k == 0)
                .collect(),
        };
        let n: u64 = counts.iter().sum();
        loop {
            if levels.len() == 1 {
                return levels;
            }
            let now = levels.cost(counts, volume);
            let merged = |l: usize| {
                let mut m = levels.clone();
                m.first.remove(l + 1);
                m
            };
            let (best, cost) = (0..levels.len() - 1)
                .map(|l| (l, merged(l).cost(counts, volume)))
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            let too_many = levels.cells(volume) > CELLS_PER_SPHERE * n as f64;
            if too_many {
                // The finest level into the next: it has the most cells.
                let l = levels.len() - 2;
                levels = merged(l);
            } else if cost < now {
                levels = merged(best);
            } else {
                return levels;
            }
        }
    }

    /// The levels for the radii `radii` (each rank's own spheres) in a box
    /// of `volume`, up to `r_max` (global; `None`: the largest of the
    /// radii). From global counts, so the same on every rank; one level
    /// when there is nothing to search. Collective.
    pub fn for_radii(
        comm: &dyn crate::comm::Comm,
        volume: f64,
        radii: impl Iterator<Item = f64> + Clone,
        r_max: Option<f64>,
    ) -> Self {
        Self::for_radii_gaining(comm, volume, radii, r_max, 0.0)
    }

    /// [`Levels::for_radii`], or the single grid when the levels' modelled
    /// [`Levels::gain`] is below `least`. Collective.
    pub fn for_radii_gaining(
        comm: &dyn crate::comm::Comm,
        volume: f64,
        radii: impl Iterator<Item = f64> + Clone,
        r_max: Option<f64>,
        least: f64,
    ) -> Self {
        let (lo, hi) = radii.clone().fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
            (lo.min(r), hi.max(r))
        });
        let r_min = comm.min_f64(lo);
        let r_max = r_max.unwrap_or_else(|| comm.max_f64(hi));
        // No sphere at all (or no finite radius): nothing to search.
        if !(r_max.is_finite() && r_max > 0.0 && r_min.is_finite() && r_min <= r_max) {
            return Levels::single(r_max.max(0.0));
        }
        let local = class_counts(r_max, r_min, radii);
        let counts: Vec<u64> = local.iter().map(|&c| comm.sum_u64(c)).collect();
        Levels::choose_gaining(r_max, &counts, volume, least)
    }

    /// [`Levels::choose`], or the single grid when the levels' modelled
    /// [`Levels::gain`] is below `least`.
    pub fn choose_gaining(r_max: f64, counts: &[u64], volume: f64, least: f64) -> Self {
        let levels = Levels::choose(r_max, counts, volume);
        if levels.is_single() || levels.gain(counts, volume) >= least {
            levels
        } else {
            Levels::single(r_max)
        }
    }

    /// The modelled cost of a pass on the single grid over its cost on
    /// these levels, for class counts `counts` in `volume` (1 for one
    /// level).
    pub fn gain(&self, counts: &[u64], volume: f64) -> f64 {
        Levels::single(self.r_max).cost(counts, volume) / self.cost(counts, volume)
    }

    /// Cells of all level grids in a box of `volume`.
    fn cells(&self, volume: f64) -> f64 {
        (0..self.len())
            .map(|l| volume / (2.0 * self.upper(l)).powi(3))
            .sum()
    }

    /// The modelled cost of a force pass over spheres of class counts
    /// `counts` in `volume`, in tested candidates.
    fn cost(&self, counts: &[u64], volume: f64) -> f64 {
        let level_count = |l: usize| -> f64 {
            let end = self.first.get(l + 1).copied().unwrap_or(counts.len());
            counts[self.first[l]..end].iter().sum::<u64>() as f64
        };
        let mut total = COST_CELL * self.cells(volume);
        if self.len() > 1 {
            total += COST_INDEX * counts.iter().sum::<u64>() as f64;
        }
        for (k, &nk) in counts.iter().enumerate() {
            if nk == 0 {
                continue;
            }
            // A sphere of class k, at three quarters of its class's top.
            let r = 0.75 * self.r_max * 0.5f64.powi(k as i32);
            let per: f64 = (0..self.len())
                .map(|b| {
                    let h = 2.0 * self.upper(b);
                    let span = h + 2.0 * (r + self.upper(b));
                    let m = span / h;
                    span.powi(3) * level_count(b) / volume + COST_RUN * m * m
                })
                .sum();
            total += nk as f64 * per;
        }
        total
    }

    /// The cell grid of level `l` in `box_grid`'s box, for radii seen
    /// grown by `reach_factor` (growth and inflation).
    pub fn grid(&self, l: usize, box_grid: &CellGrid, reach_factor: f64) -> CellGrid {
        CellGrid::new(
            box_grid.lo,
            box_grid.len,
            box_grid.periodic,
            2.0 * self.upper(l) * reach_factor,
        )
    }
}

/// Sentinel: a plane with no held point.
const ABSENT: u32 = u32::MAX;

/// The cells of one level over the planes (along the slab axis) that hold
/// some point here.
#[derive(Debug, Clone, Default)]
struct LevelCells {
    grid: Option<CellGrid>,
    /// Local plane of each global plane of the level grid, or `ABSENT`.
    plane_of: Vec<u32>,
    /// `start[c]..start[c + 1]` is local cell `c` in [`Index::order`]; one
    /// more entry at the end.
    start: Vec<u32>,
}

impl LevelCells {
    fn grid(&self) -> &CellGrid {
        self.grid.as_ref().expect("level grid")
    }

    /// Local cell of global cell coordinates `c` (its plane held here).
    #[inline]
    fn local(&self, c: [usize; 3]) -> Option<usize> {
        let g = self.grid();
        let [a, b, d] = g.order;
        let s = self.plane_of[c[a]];
        (s != ABSENT).then(|| (s as usize * g.n[b] + c[b]) * g.n[d] + c[d])
    }
}

/// The points held here sorted by (level, level cell): a permutation of
/// them, and where each cell of each level starts in it.
#[derive(Debug, Clone, Default)]
pub struct Index {
    levels: Vec<LevelCells>,
    /// Index (in the caller's order) of each point in level order.
    pub order: Vec<u32>,
    /// Scratch: the level of each point, then its local cell.
    key: Vec<u32>,
}

/// The integer cell range `[lo, hi]` (unwrapped) that `[x - reach, x +
/// reach]` touches along axis `a` of `g`, widened by a few roundings.
#[inline]
fn axis_range(g: &CellGrid, a: usize, x: f64, reach: f64) -> (i64, i64) {
    let reach = reach * (1.0 + 1e-12) + 1e-12 * g.len[a];
    let t = |y: f64| ((y - g.lo[a]) / g.h[a]).floor() as i64;
    (t(x - reach), t(x + reach))
}

/// The cells `[lo, hi]` of an axis of `n` cells, in ascending global order,
/// as at most two inclusive runs (wrapped on a periodic axis, cut at
/// walls); and whether the range wrapped or covers the whole axis (then a
/// separation may need the minimum image).
#[inline]
fn axis_runs(n: usize, periodic: bool, lo: i64, hi: i64) -> ([(usize, usize); 2], usize, bool) {
    let n_i = n as i64;
    let mut out = [(0, 0); 2];
    if !periodic {
        let (lo, hi) = (lo.max(0), hi.min(n_i - 1));
        if lo > hi {
            return (out, 0, false);
        }
        out[0] = (lo as usize, hi as usize);
        return (out, 1, false);
    }
    if hi - lo + 1 >= n_i {
        out[0] = (0, n - 1);
        return (out, 1, true);
    }
    let fold = 2 * (hi - lo + 1) >= n_i;
    if lo < 0 {
        out[0] = (0, hi as usize);
        out[1] = ((lo + n_i) as usize, n - 1);
        (out, 2, true)
    } else if hi >= n_i {
        out[0] = (0, (hi - n_i) as usize);
        out[1] = (lo as usize, n - 1);
        (out, 2, true)
    } else {
        out[0] = (lo as usize, hi as usize);
        (out, 1, fold)
    }
}

impl Index {
    /// Sorts the `pos.len()` points (centres `pos`, radii `radius(i)`) by
    /// (level, cell of their level's grid `grids[l]`), in the caller's
    /// order within a cell.
    /// The buffers are reused from the last build. Fallible: an error when
    /// the memory cannot be had.
    pub fn build(
        &mut self,
        levels: &Levels,
        grids: Vec<CellGrid>,
        pos: &[[f64; 3]],
        radius: impl Fn(usize) -> f64,
    ) -> crate::Result<()> {
        let n = pos.len();
        let what = "neighbour search (level index)";
        if self.key.len() != n {
            self.key = Vec::new();
            self.key = crate::error::try_filled(n, 0u32, what)?;
            self.order = Vec::new();
            self.order = crate::error::try_filled(n, 0u32, what)?;
        }
        self.levels.resize_with(levels.len(), LevelCells::default);
        for (cells, g) in self.levels.iter_mut().zip(grids) {
            cells.plane_of.clear();
            cells.plane_of.resize(g.planes(), ABSENT);
            cells.grid = Some(g);
        }
        // The planes each level holds points in.
        for (i, p) in pos.iter().enumerate() {
            let l = levels.level_of(radius(i));
            let cells = &mut self.levels[l];
            let g = cells.grid();
            let plane = g.coords_of(p)[g.order[0]];
            cells.plane_of[plane] = 0;
            self.key[i] = l as u32;
        }
        let mut base = 0usize;
        let mut offsets = Vec::with_capacity(self.levels.len());
        for cells in &mut self.levels {
            let mut held = 0u32;
            for s in cells.plane_of.iter_mut() {
                if *s != ABSENT {
                    *s = held;
                    held += 1;
                }
            }
            let count = held as usize * cells.grid().plane_cells();
            cells.start.clear();
            cells
                .start
                .try_reserve_exact(count + 1)
                .map_err(|_| crate::Error::OutOfMemory {
                    what: what.into(),
                    bytes: 4.0 * (count + 1) as f64,
                })?;
            cells.start.resize(count + 1, 0);
            offsets.push(base);
            base += count;
        }
        // Count per cell, then a stable scatter (by the caller's order).
        for (i, p) in pos.iter().enumerate() {
            let cells = &mut self.levels[self.key[i] as usize];
            let c = cells
                .local(cells.grid().coords_of(p))
                .expect("marked plane");
            cells.start[c + 1] += 1;
            self.key[i] = (c as u64 + offsets[self.key[i] as usize] as u64) as u32;
        }
        let mut at = 0u32;
        let mut fill: Vec<u32> = Vec::with_capacity(base);
        for cells in &mut self.levels {
            let count = cells.start.len() - 1;
            for c in 0..count {
                let k = cells.start[c + 1];
                cells.start[c] = at;
                fill.push(at);
                at += k;
            }
            cells.start[count] = at;
        }
        for i in 0..n {
            let k = self.key[i] as usize;
            self.order[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        Ok(())
    }

    /// Number of levels indexed.
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// The grid of level `l`.
    pub fn grid(&self, l: usize) -> &CellGrid {
        self.levels[l].grid()
    }

    /// The runs of [`Index::order`] (half-open) that hold the cells of
    /// level `l` touched by the ball of radius `reach` around `p`, appended
    /// to `out` in ascending global cell order (slab, middle and fastest
    /// axes). Returns whether some separation to them may need the minimum
    /// image.
    pub fn runs(&self, l: usize, p: &[f64; 3], reach: f64, out: &mut Vec<(usize, usize)>) -> bool {
        let cells = &self.levels[l];
        let g = cells.grid();
        let [a, b, d] = g.order;
        let range = |k: usize| {
            let (lo, hi) = axis_range(g, k, p[k], reach);
            axis_runs(g.n[k], g.periodic[k], lo, hi)
        };
        let (ra, la, fa) = range(a);
        let (rb, lb, fb) = range(b);
        let (rd, ld, fd) = range(d);
        let start = &cells.start;
        for &(a0, a1) in &ra[..la] {
            for ca in a0..=a1 {
                let s = cells.plane_of[ca];
                if s == ABSENT {
                    continue;
                }
                for &(b0, b1) in &rb[..lb] {
                    for cb in b0..=b1 {
                        let row = (s as usize * g.n[b] + cb) * g.n[d];
                        for &(d0, d1) in &rd[..ld] {
                            let (lo, hi) = (start[row + d0] as usize, start[row + d1 + 1] as usize);
                            if lo < hi {
                                out.push((lo, hi));
                            }
                        }
                    }
                }
            }
        }
        fa || fb || fd
    }

    /// The range of [`Index::order`] holding level `l`.
    pub fn level_range(&self, l: usize) -> std::ops::Range<usize> {
        let s = &self.levels[l].start;
        s[0] as usize..s[s.len() - 1] as usize
    }

    /// Bytes of the index per point, at most (order and key, 4 each, and
    /// the cells' starts, [`CELLS_PER_SPHERE`] of 4 bytes).
    pub const BYTES_PER_POINT: f64 = 8.0 + 4.0 * CELLS_PER_SPHERE;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_halve_exactly() {
        assert_eq!(class_of(1.0, 1.0), 0);
        assert_eq!(class_of(1.0, 0.5000001), 0);
        assert_eq!(class_of(1.0, 0.5), 1);
        assert_eq!(class_of(1.0, 0.01), 6);
        assert_eq!(
            class_counts(1.0, 0.3, [1.0, 0.6, 0.3].into_iter()),
            vec![2, 1]
        );
    }

    #[test]
    fn one_size_and_narrow_ranges_are_one_level() {
        let box_v = 1000.0;
        assert!(Levels::choose(1.0, &[10_000], box_v).is_single());
        // Uniform 0.5..1: nearly all in class 0.
        assert!(Levels::choose(1.0, &[10_000, 1], box_v).is_single());
    }

    #[test]
    fn a_bimodal_one_to_ten_mixture_gets_two_levels() {
        // 0.998 by number at 0.1, 0.002 at 1.0 (classes 0 and 3).
        let counts = [760, 0, 0, 379_000];
        let l = Levels::choose(1.0, &counts, 8000.0);
        assert_eq!(l.len(), 2, "{l:?}");
        assert_eq!(l.level_of(1.0), 0);
        assert_eq!(l.level_of(0.1), 1);
        assert_eq!(l.upper(1), 1.0 / 8.0);
        assert_eq!(class_of(1.0, 0.1), 3);
    }

    /// Levels that promise less than the least gain asked for are the
    /// single grid (a deletion's [`crate::delete::levels::least_gain`]):
    /// the class counts of `--psd lognormal:0.000910,0.25 --box
    /// 0.1,0.1,0.1` (two levels, a modelled gain of about 3) and of the
    /// 1:10 mixture in a box of 20 (about 100).
    #[test]
    fn levels_that_gain_less_than_asked_are_the_single_grid() {
        let (narrow, volume) = ([131_677, 992_092, 72_750], 1e-3);
        let l = Levels::choose(0.00247, &narrow, volume);
        assert_eq!(l.len(), 2, "{l:?}");
        let gain = l.gain(&narrow, volume);
        assert!(gain > 2.0 && gain < 5.0, "{gain}");
        assert!(Levels::choose_gaining(0.00247, &narrow, volume, 16.0).is_single());
        assert_eq!(Levels::choose_gaining(0.00247, &narrow, volume, 0.0), l);
        let bimodal = [6_375, 0, 0, 3_179_358];
        let l = Levels::choose(1.0, &bimodal, 8000.0);
        let gain = l.gain(&bimodal, 8000.0);
        assert!(gain > 50.0, "{gain}");
        assert_eq!(Levels::choose_gaining(1.0, &bimodal, 8000.0, 16.0), l);
        assert_eq!(Levels::single(1.0).gain(&bimodal, 8000.0), 1.0);
    }

    #[test]
    fn runs_find_every_point_within_reach_in_a_global_order() {
        // Against brute force, on walls and periodic axes, for two levels.
        for periodic in [[false; 3], [true; 3], [true, false, true]] {
            let g = CellGrid::new([0.0; 3], [6.0, 5.0, 7.0], periodic, 2.0);
            let levels = Levels {
                r_max: 1.0,
                first: vec![0, 3],
            };
            let mut s = crate::rng::CellStream::new(4, 5, 6);
            let pts: Vec<([f64; 3], f64)> = (0..600)
                .map(|_| {
                    let p = [0, 1, 2].map(|a| g.lo[a] + g.len[a] * s.uniform());
                    let r = if s.uniform() < 0.1 {
                        0.6 + 0.4 * s.uniform()
                    } else {
                        0.1
                    };
                    (p, r)
                })
                .collect();
            let grids = (0..2).map(|l| levels.grid(l, &g, 1.0)).collect();
            let mut index = Index::default();
            let pos: Vec<[f64; 3]> = pts.iter().map(|p| p.0).collect();
            index.build(&levels, grids, &pos, |i| pts[i].1).unwrap();
            let mut runs = Vec::new();
            for (p, r) in &pts {
                for l in 0..2 {
                    runs.clear();
                    let reach = r + levels.upper(l);
                    index.runs(l, p, reach, &mut runs);
                    let found: Vec<usize> = runs
                        .iter()
                        .flat_map(|&(lo, hi)| lo..hi)
                        .map(|k| index.order[k] as usize)
                        .collect();
                    let mut unique = found.clone();
                    unique.sort_unstable();
                    unique.dedup();
                    assert_eq!(unique.len(), found.len(), "a point twice");
                    for (j, (q, rq)) in pts.iter().enumerate() {
                        if levels.level_of(*rq) == l && g.distance2(p, q).sqrt() < reach {
                            assert!(found.contains(&j), "missed {j} at level {l}");
                        }
                    }
                }
            }
        }
    }
}
