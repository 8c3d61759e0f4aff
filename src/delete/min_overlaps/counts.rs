//! Algorithm 2's overlap counts: atomic during a round's sweeps, and the
//! plain passes over them and the states between sweeps (marking a
//! round's candidates, the round's end).
//!
//! The passes touch every owned candidate each round, so they are written
//! as branch-free loops over plain integers that the compiler turns into
//! vectors: nothing writes the counts while they run, so reading them as
//! plain integers races with nothing. Before, they read each count
//! atomically and branched on each state (about 15 % of perf's samples on
//! a one-thread run of 1.7e7 candidates).

use super::{alive, gone};
use crate::delete::{state, Context};
use crate::measure::volume_fixed;
use crate::particles::CellRows;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU16, AtomicU32, Ordering};

/// An overlap count, atomic for the sweeps.
pub(super) trait Count: Sync + Send {
    /// The plain integer of the same size.
    type Int: Copy + Into<u32> + Send + Sync;
    fn zero() -> Self;
    fn get(&self) -> u32;
    /// Lowers the count by one: locked, or a plain load and store when the
    /// sweep is `alone` on its thread (see [`crate::delete::set_bits`]).
    fn decrement(&self, alone: bool);
    /// Raises the count by `n`, the same way.
    fn add(&self, n: u32, alone: bool);
    /// The counts as plain integers, for a pass between sweeps (when no
    /// thread writes them).
    fn plain(counts: &[Self]) -> &[Self::Int]
    where
        Self: Sized;
}

macro_rules! count_impl {
    ($atomic:ty, $int:ty) => {
        impl Count for $atomic {
            type Int = $int;
            fn zero() -> Self {
                <$atomic>::new(0)
            }
            #[inline]
            fn get(&self) -> u32 {
                self.load(Ordering::Relaxed) as u32
            }
            #[inline]
            fn decrement(&self, alone: bool) {
                if alone {
                    self.store(
                        self.load(Ordering::Relaxed).wrapping_sub(1),
                        Ordering::Relaxed,
                    );
                } else {
                    self.fetch_sub(1, Ordering::Relaxed);
                }
            }
            #[inline]
            fn add(&self, n: u32, alone: bool) {
                if alone {
                    let sum = self.load(Ordering::Relaxed).wrapping_add(n as $int);
                    self.store(sum, Ordering::Relaxed);
                } else {
                    self.fetch_add(n as $int, Ordering::Relaxed);
                }
            }
            fn plain(counts: &[Self]) -> &[$int] {
                // SAFETY: the atomic has the size, alignment and bit
                // validity of the integer; the shared borrow of `counts`
                // lasts through the pass, in which no thread writes them
                // (the sweeps that do have ended).
                unsafe { std::slice::from_raw_parts(counts.as_ptr() as *const $int, counts.len()) }
            }
        }
    };
}
count_impl!(AtomicU16, u16);
count_impl!(AtomicU32, u32);

/// Rows of a chunk of the passes.
const CHUNK: usize = 1 << 14;

/// The edges of a tile of the work, in cells: planes, rows of a plane,
/// cells along a row (the fastest axis).
const TILE: [usize; 3] = [4, 16, 32];

/// The owned cells as tiles of [`TILE`] cells, each a set of lines of
/// consecutive cells, in the order the round's work visits them.
///
/// A part of the work (4096 marked cells, see [`Context::decide_cells`])
/// taken in memory order is a slab a few rows thick across a whole plane,
/// and its searches read three planes' worth of rows: beyond the L2 cache,
/// and at 10^8 (a plane of 27 MB per rank) beyond the L3 too. Tiles keep a
/// part's neighbourhoods a few tiles deep. The order of the visits changes
/// only the work, never a decision.
struct Tiles {
    /// Local slots of the owned planes.
    planes: std::ops::Range<usize>,
    /// Rows of a plane, cells of a row.
    rows: usize,
    along: usize,
    /// Tiles along each of the three.
    n: [usize; 3],
}

impl Tiles {
    fn new(plan: &crate::plan::Plan) -> Self {
        let pc = plan.grid.plane_cells();
        let owned = plan.owned_cells();
        let [_, b, d] = plan.grid.order;
        let (rows, along) = (plan.grid.n[b], plan.grid.n[d]);
        let planes = owned.start / pc..owned.end / pc;
        let cells = [planes.len(), rows, along];
        Tiles {
            planes,
            rows,
            along,
            n: std::array::from_fn(|k| cells[k].div_ceil(TILE[k])),
        }
    }

    fn len(&self) -> usize {
        self.n.iter().product()
    }

    /// Calls `f` with each line of tile `t` (local cells), in memory order.
    fn lines(&self, t: usize, mut f: impl FnMut(std::ops::Range<usize>)) {
        let k = [
            t / (self.n[1] * self.n[2]),
            t / self.n[2] % self.n[1],
            t % self.n[2],
        ];
        let span = |k: usize, edge: usize, lo: usize, hi: usize| {
            lo + k * edge..(lo + (k + 1) * edge).min(hi)
        };
        let cells = span(k[2], TILE[2], 0, self.along);
        for slot in span(k[0], TILE[0], self.planes.start, self.planes.end) {
            for row in span(k[1], TILE[1], 0, self.rows) {
                let line = (slot * self.rows + row) * self.along;
                f(line + cells.start..line + cells.end);
            }
        }
    }
}

/// Marks the owned candidates still present whose count is at least `m`:
/// returns the owned cells holding one (the round's work, tile by tile:
/// [`Tiles`]) and how many were marked.
pub(super) fn mark<C: Count>(
    ctx: &Context,
    count: &[C],
    states: &mut [u8],
    m: u32,
) -> (Vec<u32>, u64) {
    let owned = ctx.store.owned(ctx.plan);
    let count = C::plain(count);
    let marked: u64 = states[owned.clone()]
        .par_chunks_mut(CHUNK)
        .zip(count.par_chunks(CHUNK))
        .map(|(states, count)| {
            let mut n = 0u32;
            for (s, &c) in states.iter_mut().zip(count) {
                let hit = alive(*s) & (c.into() >= m);
                *s |= hit as u8 * state::CANDIDATE;
                n += hit as u32;
            }
            n as u64
        })
        .sum();
    if marked == 0 {
        return (Vec::new(), 0);
    }
    let tiles = Tiles::new(ctx.plan);
    let snapshot: &[u8] = states;
    let work = (0..tiles.len())
        .into_par_iter()
        .fold(Vec::new, |mut work, t| {
            tiles.lines(t, |line| {
                marked_cells(&ctx.store.cell_start, line, snapshot, &mut work)
            });
            work
        })
        .reduce(Vec::new, |mut a, b| {
            a.extend(b);
            a
        });
    (work, marked)
}

/// Appends to `work` the cells of `cells` (ascending) holding a row whose
/// state has `CANDIDATE`, eight states at a time as one word: a round marks
/// a few in a hundred, so most words have none.
fn marked_cells(
    cell_start: &[u32],
    cells: std::ops::Range<usize>,
    states: &[u8],
    work: &mut Vec<u32>,
) {
    const LANES: u64 = 0x0101_0101_0101_0101;
    let rows = cell_start[cells.start] as usize..cell_start[cells.end] as usize;
    let mut c = cells.start;
    let mut last = usize::MAX;
    let mut seen = |row: usize, work: &mut Vec<u32>| {
        while cell_start[c + 1] as usize <= row {
            c += 1;
        }
        if c != last {
            work.push(c as u32);
            last = c;
        }
    };
    let mut i = rows.start;
    while i + 8 <= rows.end {
        let word = u64::from_le_bytes(states[i..i + 8].try_into().expect("eight states"));
        let mut hits = word & (LANES * state::CANDIDATE as u64);
        while hits != 0 {
            seen(i + hits.trailing_zeros() as usize / 8, work);
            hits &= hits - 1;
        }
        i += 8;
    }
    for (k, &s) in states[i..rows.end].iter().enumerate() {
        if s & state::CANDIDATE != 0 {
            seen(i + k, work);
        }
    }
}

/// The end of a round over the owned `states` and their `count`s: the
/// round's deletions and their volume, the remaining pairs (each counted by
/// both of its candidates' owners) and the largest count left; the round's
/// flags cleared.
pub(super) fn round_end<C: Count>(
    ctx: &Context,
    count: &[C],
    states: &mut [u8],
) -> (u64, u128, u64, u32) {
    let first = ctx.store.owned(ctx.plan).start;
    let box_volume = ctx.plan.grid.volume();
    let uniform = ctx.store.radius.uniform();
    let count = C::plain(count);
    let (deleted, volume, counted, top) = states
        .par_chunks_mut(CHUNK)
        .zip(count.par_chunks(CHUNK))
        .enumerate()
        .map(|(part, (states, count))| {
            let mut volume = 0u128;
            if uniform.is_none() {
                for (k, &s) in states.iter().enumerate() {
                    if gone(s) {
                        let i = first + part * CHUNK + k;
                        volume += volume_fixed(ctx.store.r(i), box_volume);
                    }
                }
            }
            // A chunk's deletions and counts fit in 32 bits (at most 2^14
            // rows of counts below 2^16), and sizes are summed in 64.
            let (mut deleted, mut counted, mut top) = (0u32, 0u64, 0u32);
            for (s, &c) in states.iter_mut().zip(count) {
                deleted += gone(*s) as u32;
                *s &= !(state::CANDIDATE | state::DECIDED);
                let n = if alive(*s) { c.into() } else { 0 };
                counted += n as u64;
                top = top.max(n);
            }
            (deleted as u64, volume, counted, top)
        })
        .reduce(
            || (0, 0, 0, 0),
            |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3.max(b.3)),
        );
    // One radius: every deletion has the same fixed-point volume, so the
    // sum is their number times it, exactly.
    let volume = match uniform {
        Some(r) => deleted as u128 * volume_fixed(r, box_volume),
        None => volume,
    };
    (deleted, volume, counted, top)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tiles' lines cover every owned cell once, on walls and periodic
    /// slabs, one rank and three, edges that divide the grid and not.
    #[test]
    fn tiles_cover_the_owned_cells_once() {
        use crate::grid::CellGrid;
        use crate::plan::Plan;
        for (len, periodic) in [([9.0, 40.0, 70.0], false), ([37.0, 33.0, 64.0], true)] {
            let grid = CellGrid::new([0.0; 3], len, [periodic; 3], 1.0);
            for ranks in [1, 3] {
                for rank in 0..ranks {
                    let plan = Plan::new(grid.clone(), rank, ranks).unwrap();
                    let tiles = Tiles::new(&plan);
                    let mut seen = vec![0u8; plan.local_cells()];
                    for t in 0..tiles.len() {
                        tiles.lines(t, |line| {
                            assert!(!line.is_empty());
                            line.for_each(|c| seen[c] += 1);
                        });
                    }
                    for (c, &n) in seen.iter().enumerate() {
                        let owned = plan.owned_cells().contains(&c);
                        assert_eq!(n, owned as u8, "cell {c}, rank {rank} of {ranks}");
                    }
                }
            }
        }
    }

    /// The cells found eight states at a time are those a plain test of
    /// each cell's rows finds: empty cells, cells shorter and longer than
    /// a word, marks at either end of a word, other bits set.
    #[test]
    fn marked_cells_are_the_cells_with_a_mark() {
        let mut next = crate::rng::test_stream(0x5851_f42d_4c95_7f2du64);
        for _ in 0..200 {
            let cells = 1 + (next() % 60) as usize;
            let mut cell_start = vec![0u32];
            for _ in 0..cells {
                let rows = [0, 1, 3, 7, 8, 9, 20][(next() % 7) as usize];
                cell_start.push(cell_start.last().unwrap() + rows);
            }
            let rows = *cell_start.last().unwrap() as usize;
            let density = next() % 4;
            let states: Vec<u8> = (0..rows)
                .map(|_| {
                    let other = (next() as u8) & !state::CANDIDATE;
                    let marked = next() % 8 < density;
                    other | if marked { state::CANDIDATE } else { 0 }
                })
                .collect();
            let first = (next() % cells as u64) as usize;
            let plain: Vec<u32> = (first..cells)
                .filter(|&c| {
                    let rows = cell_start[c] as usize..cell_start[c + 1] as usize;
                    states[rows].iter().any(|s| s & state::CANDIDATE != 0)
                })
                .map(|c| c as u32)
                .collect();
            let mut work = vec![7];
            marked_cells(&cell_start, first..cells, &states, &mut work);
            assert_eq!(work[0], 7, "appends");
            assert_eq!(work[1..], plain[..]);
        }
    }
}
