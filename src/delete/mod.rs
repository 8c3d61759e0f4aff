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

pub mod checkpoint;
pub mod greedy;
pub mod levels;
pub mod min_overlaps;
pub mod neighbourhood;
pub mod priority;
pub mod row_scan;
pub mod to_target;
mod window;

use crate::candidates::Candidates;
use crate::comm::Comm;
use crate::ghost;
use crate::insert::OFFSET_BITS;
use crate::particles::CellRows;
use crate::plan::Plan;
use crate::rng;
use levels::LevelSearch;
use neighbourhood::{Conflicts, Neighbourhood, Reach};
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

/// Up to this many searched rows in a cell read the store in place
/// ([`row_scan`]) under [`Search::InPlace`]; more share one gathered
/// neighbourhood.
const SCAN_IN_PLACE: usize = 3;

/// How the searched rows of a cell find their conflicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// One gather of the neighbourhood's included rows, shared by the
    /// cell's searched rows. The choice when few rows are included: a
    /// gather converts only those, and each search then tests only those
    /// (algorithm 1's bands, priority's undecided and kept rows). Reading
    /// the store in place there made algorithm 1's delete stage 30 %
    /// slower (see the README).
    Gathered,
    /// A cell with at most [`SCAN_IN_PLACE`] searched rows reads each
    /// straight from the store, testing every row of the neighbourhood
    /// and the included state only of those within reach; more share one
    /// gather. The choice when most rows are included (algorithm 2, whose
    /// rounds search one or two rows of a cell among rows still present).
    InPlace,
    /// [`Search::Gathered`], the gather slid along a row of cells
    /// ([`window`]): for sweeps in which `include` only ever turns false
    /// (a row included once may be left out later, never the reverse) and
    /// whose rule reads every conflict's state again, since the columns it
    /// keeps were gathered up to two cells earlier (algorithm 1's bands).
    /// [`Context::conflict_counts`] and [`Context::any_conflict`] slide it
    /// too, over states that do not change during the pass.
    Window,
}

/// What the deletion algorithms look at: the held candidates and the
/// overlap that counts as a conflict.
pub struct Context<'a> {
    pub plan: &'a Plan,
    pub store: &'a Candidates,
    pub comm: &'a dyn Comm,
    /// Overlaps up to this fraction of the smaller radius are tolerated.
    pub threshold: f64,
    /// Seed of the visiting priority.
    pub seed: u64,
    priorities: rng::Priorities,
    reach: Reach,
    /// The conflict search on levels of cells, when the size distribution
    /// is wide enough for more than one level (else the single-grid kernel).
    levels: Option<LevelSearch>,
}

impl<'a> Context<'a> {
    /// The context of a deletion, with the conflict search on levels of
    /// cells when [`crate::levels::Levels::choose`] picks more than one.
    /// Collective.
    pub fn new(
        plan: &'a Plan,
        store: &'a Candidates,
        comm: &'a dyn Comm,
        threshold: f64,
        seed: u64,
    ) -> crate::Result<Self> {
        let mut ctx = Self::single(plan, store, comm, threshold, seed);
        ctx.levels = LevelSearch::new(plan, comm, store)?;
        Ok(ctx)
    }

    /// The context with the single-grid kernel whatever the distribution.
    pub fn single(
        plan: &'a Plan,
        store: &'a Candidates,
        comm: &'a dyn Comm,
        threshold: f64,
        seed: u64,
    ) -> Self {
        let unit = (1u64 << OFFSET_BITS) as f64;
        Context {
            plan,
            store,
            comm,
            threshold,
            seed,
            priorities: rng::Priorities::new(seed),
            reach: Reach {
                step: plan.grid.h.map(|h| h / unit),
                threshold,
            },
            levels: None,
        }
    }

    /// The context with the given conflict search (None: the single grid).
    pub fn with_search(mut self, search: Option<LevelSearch>) -> Self {
        self.levels = search;
        self
    }

    /// The level search, if the deletion uses one.
    pub fn level_search(&self) -> Option<&LevelSearch> {
        self.levels.as_ref()
    }

    /// The visiting priority of the candidate with id `id` (smaller comes first).
    #[inline]
    pub fn priority(&self, id: u64) -> (u64, u64) {
        self.priorities.of(id)
    }

    /// Calls `visit(row, id, conflicts)` for every row `i` of local cell `c`
    /// for which `select(i)` holds, with its conflicts among the rows of the
    /// cell's neighbourhood for which `include` holds, found as `search`
    /// says (a gather only if some row is selected). `select` implies
    /// `include`.
    #[inline]
    pub fn visit_cell(
        &self,
        nb: &mut Neighbourhood,
        c: usize,
        search: Search,
        include: impl Fn(usize) -> bool,
        select: impl Fn(usize) -> bool,
        mut visit: impl FnMut(usize, u64, Conflicts),
    ) {
        let rows = self.store.cell(c);
        // Counted only as far as the choice of search needs.
        let in_place = match search {
            Search::Gathered | Search::Window => 0,
            Search::InPlace => SCAN_IN_PLACE,
        };
        let selected = rows
            .clone()
            .filter(|&i| select(i))
            .take(in_place + 1)
            .count();
        if selected == 0 {
            return;
        }
        if let Some(search) = &self.levels {
            for i in rows.filter(|&i| select(i)) {
                let id = levels::id_of(self.plan, self.store, c, i);
                visit(i, id, search.conflicts(nb, self, c, i, &include));
            }
            return;
        }
        if let (Some(r), true) = (self.store.radius.uniform(), selected <= in_place) {
            let (plan, store) = (self.plan, self.store);
            for i in rows.filter(|&i| select(i)) {
                let id = store.id(plan, c, i);
                let scan = nb.row_scan();
                visit(
                    i,
                    id,
                    scan.conflicts(plan, store, c, i, &include, &self.reach, r),
                );
            }
            return;
        }
        match search {
            Search::Window => nb.gather_window(self.plan, self.store, c, include),
            _ => nb.gather(self.plan, self.store, c, include),
        }
        for e in nb.centre() {
            let (i, id) = nb.entry(e);
            if select(i) {
                visit(i, id, nb.conflicts(e, &self.reach, &self.store.radius));
            }
        }
    }

    /// The global id of held candidate `i`.
    pub fn id(&self, i: usize) -> u64 {
        self.store.id(self.plan, self.store.cell_of(i), i)
    }

    /// Calls `f(nb, c)` for every local cell `c` of `cells`, in parallel,
    /// each thread with its own neighbourhood buffer.
    pub fn for_each_cell(
        &self,
        cells: std::ops::Range<usize>,
        f: impl Fn(&mut Neighbourhood, usize) + Sync,
    ) {
        let least = cells_per_task(cells.len());
        cells
            .into_par_iter()
            .with_min_len(least)
            .for_each_init(Neighbourhood::default, |nb, c| f(nb, c));
    }

    /// Calls `set(row, count)` for each owned candidate `alive` selects,
    /// with its count of conflicts among the held candidates `alive`
    /// selects, in parallel: each row counts its own, from the bits of the
    /// gathered kernel's masks, on a gather slid along a row (`alive` must
    /// not change meanwhile). Counting each pair once for both costs a
    /// write per conflict, more than the tests it saves.
    pub fn conflict_counts(
        &self,
        alive: impl Fn(usize) -> bool + Sync,
        set: impl Fn(usize, u32) + Sync,
    ) {
        let (reach, radius) = (&self.reach, &self.store.radius);
        self.for_each_cell(self.plan.owned_cells(), |nb, c| {
            let rows = self.store.cell(c);
            if !rows.clone().any(&alive) {
                return;
            }
            if let Some(search) = &self.levels {
                for i in rows.filter(|&i| alive(i)) {
                    set(i, search.conflicts(nb, self, c, i, &alive).len() as u32);
                }
                return;
            }
            nb.gather_window(self.plan, self.store, c, &alive);
            for e in nb.centre() {
                set(nb.entry(e).0, nb.count_conflicts(e, reach, radius) as u32);
            }
        });
    }

    /// For each of `rows` (ascending), in parallel, whether `stop(row, id,
    /// conflict's row, conflict's id)` holds for some conflict among the
    /// rows for which `include` holds (which it does for each of `rows`).
    /// Consecutive rows of one cell share one gather, slid along a row
    /// ([`Search::Window`]: `include` must not change during the call),
    /// and a search ends at the first block of entries where `stop` holds.
    pub fn any_conflict(
        &self,
        rows: &[u32],
        include: impl Fn(usize) -> bool + Sync,
        stop: impl Fn(usize, u64, usize, u64) -> bool + Sync,
    ) -> Vec<bool> {
        let store = self.store;
        rows.par_chunks(1024)
            .map_init(Neighbourhood::default, |nb, part| {
                let mut out = Vec::with_capacity(part.len());
                let mut cell = usize::MAX;
                let mut cursor = 0..0;
                for &i in part {
                    let i = i as usize;
                    if cell == usize::MAX || !store.cell(cell).contains(&i) {
                        cell = store.cell_of(i);
                        if self.levels.is_none() {
                            nb.gather_window(self.plan, store, cell, &include);
                            cursor = nb.centre();
                        }
                    }
                    if let Some(search) = &self.levels {
                        let id = levels::id_of(self.plan, store, cell, i);
                        let conflicts = search.conflicts(nb, self, cell, i, &include);
                        out.push(conflicts.iter().any(|(j, idj)| stop(i, id, j, idj)));
                        continue;
                    }
                    // The centre's entries are in row order, and so are `rows`.
                    let e = cursor
                        .find(|&e| nb.entry(e).0 == i)
                        .expect("every searched row is included");
                    let (_, id) = nb.entry(e);
                    let (reach, radius) = (&self.reach, &store.radius);
                    out.push(nb.any_conflict(e, reach, radius, |j, idj| stop(i, id, j, idj)));
                }
                out
            })
            .flatten_iter()
            .collect()
    }

    /// Owned rows for which `pick` holds.
    pub fn owned_where(&self, pick: impl Fn(usize) -> bool + Sync) -> Vec<u32> {
        self.store
            .owned(self.plan)
            .into_par_iter()
            .filter(|&i| pick(i))
            .map(|i| i as u32)
            .collect()
    }

    /// Owned cells holding a row for which `pick` holds.
    pub fn owned_cells_where(&self, pick: impl Fn(usize) -> bool + Sync) -> Vec<u32> {
        self.plan
            .owned_cells()
            .into_par_iter()
            .with_min_len(256)
            .filter(|&c| self.store.cell(c).any(&pick))
            .map(|c| c as u32)
            .collect()
    }

    /// Decides every owned candidate for which `pending(state)` holds, by
    /// `rule(row, id, conflicts, states)`, which returns `None` to wait,
    /// `Some(true)` to delete, `Some(false)` to keep, from the conflicts
    /// among the candidates for which `include(state)` holds (every pending
    /// one among them), found as `search` says. Decided candidates get
    /// `DECIDED` (and `DELETED`). Returns the number of halo exchange rounds.
    pub fn decide(
        &self,
        states: &mut [u8],
        search: Search,
        pending: impl Fn(u8) -> bool + Sync,
        include: impl Fn(u8) -> bool + Sync,
        rule: impl Fn(usize, u64, Conflicts, &[AtomicU8]) -> Option<bool> + Sync,
    ) -> u64 {
        let open = |s: u8| pending(s) && s & state::DECIDED == 0;
        let work = self.owned_cells_where(|i| open(states[i]));
        self.decide_cells(work, states, search, pending, include, rule)
    }

    /// [`Self::decide`] where `work` (ascending) are the owned cells that
    /// hold a pending candidate, already known.
    pub fn decide_cells(
        &self,
        mut work: Vec<u32>,
        states: &mut [u8],
        search: Search,
        pending: impl Fn(u8) -> bool + Sync,
        include: impl Fn(u8) -> bool + Sync,
        rule: impl Fn(usize, u64, Conflicts, &[AtomicU8]) -> Option<bool> + Sync,
    ) -> u64 {
        let open = |s: u8| pending(s) && s & state::DECIDED == 0;
        let alone = one_thread();
        // The gather tests every neighbouring row: by table, without a branch.
        let included: [bool; 256] = std::array::from_fn(|s| include(s as u8));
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
                let chunk = (work.len() / (8 * rayon::current_num_threads()).max(1)).clamp(1, 4096);
                let decided: usize = work
                    .par_chunks(chunk)
                    .map_init(Neighbourhood::default, |nb, part| {
                        let mut n = 0;
                        for &c in part {
                            self.visit_cell(
                                nb,
                                c as usize,
                                search,
                                |i| included[load(shared, i) as usize],
                                |i| open(load(shared, i)),
                                |i, id, conflicts| {
                                    if let Some(delete) = rule(i, id, conflicts, shared) {
                                        let bits = state::DECIDED
                                            | if delete { state::DELETED } else { 0 };
                                        // Release: what the rule wrote before
                                        // deciding (algorithm 2's counts) is
                                        // seen by whoever acquires this state.
                                        set_bits(&shared[i], bits, alone, Ordering::Release);
                                        n += 1;
                                    }
                                },
                            );
                        }
                        n
                    })
                    .sum();
                let snapshot: &[u8] = states;
                work.retain(|&c| self.store.cell(c as usize).any(|i| open(snapshot[i])));
                if decided == 0 || work.is_empty() {
                    break;
                }
            }
            ghost::refresh_halo(self.plan, self.comm, self.store, states);
            if self.comm.sum_u64(work.len() as u64) == 0 {
                return rounds;
            }
        }
    }
}

/// The fewest consecutive cells of `cells` one parallel task takes: 64
/// (a slid gather restarts at each task), fewer where that would leave
/// threads idle (a grid of wide size classes may have only 64 cells).
pub(crate) fn cells_per_task(cells: usize) -> usize {
    (cells / (8 * rayon::current_num_threads())).clamp(1, 64)
}

/// True when the sweeps run on one thread (the current rayon pool has one):
/// then a sweep's writes to states and counts need no lock prefix.
pub(crate) fn one_thread() -> bool {
    rayon::current_num_threads() == 1
}

/// Sets `bits` in `state`: a locked read-modify-write (with `order`) when
/// other threads may write the same states, a plain load and store when the
/// sweep is `alone` on its thread (the same value: nothing else writes
/// meanwhile, and a thread sees its own stores in order). The locked
/// operations were 7.7 % of perf's samples on a one-thread algorithm 2
/// run (README, "Plain stores on one thread").
#[inline]
pub(crate) fn set_bits(state: &AtomicU8, bits: u8, alone: bool, order: Ordering) {
    if alone {
        state.store(state.load(Ordering::Relaxed) | bits, Ordering::Relaxed);
    } else {
        state.fetch_or(bits, order);
    }
}

/// The states as atomics, for in-place parallel sweeps.
pub(crate) fn as_atomic(states: &mut [u8]) -> &[AtomicU8] {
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

    /// Runs algorithm 1 or 2 over hand-placed unit spheres, with a seed
    /// whose priorities visit sphere `visit_first` first (ids are implicit
    /// in the store, so the seed is searched for).
    fn survivors(spheres: &[([f64; 3], f64)], algorithm: u8, visit_first: usize) -> Vec<usize> {
        let grid = CellGrid::new([0.0; 3], [12.0; 3], [false; 3], 2.0);
        let plan = Plan::new(grid, 0, 1).unwrap();
        let (store, row_of) = Candidates::from_spheres(&plan, spheres);
        let first = |seed: u64| {
            let ctx = Context::new(&plan, &store, &Local, 0.0, seed).unwrap();
            let p = |k: usize| ctx.priority(ctx.id(row_of[k]));
            (0..spheres.len()).all(|k| k == visit_first || p(visit_first) < p(k))
        };
        let seed = (0..).find(|&s| first(s)).unwrap();
        let ctx = Context::new(&plan, &store, &Local, 0.0, seed).unwrap();
        let mut states = vec![0u8; store.len()];
        match algorithm {
            1 => {
                greedy::run(&ctx, &mut states);
            }
            _ => min_overlaps::run(&ctx, &mut states, None, |_, _| Ok(())).unwrap(),
        }
        (0..spheres.len())
            .filter(|&k| states[row_of[k]] & state::DELETED == 0)
            .collect()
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
        // A narrow distribution (the single grid) and a wide one (levels).
        sequential_check([10.0, 9.0, 8.0], "uniform:0.4,1", 2.0, false);
        sequential_check([5.0, 3.0, 3.0], "lognormal:0.05,0.6", 0.8, true);
        // A periodic axis of two cells, the fewest a scene allows (the
        // other cell at both offsets).
        sequential_check([4.0, 9.0, 6.0], "uniform:0.4,1", 2.0, false);
        // One radius (its own limit in the distance test).
        sequential_check([10.0, 9.0, 8.0], "mono", 2.0, false);
    }

    fn sequential_check(len: [f64; 3], psd: &str, insertion_fraction: f64, levels: bool) {
        let sizes = match psd {
            "mono" => crate::psd::SizeDistribution::Mono(0.7),
            _ => crate::psd::SizeDistribution::parse(psd, None).unwrap(),
        };
        let grid = CellGrid::new([0.0; 3], len, [true, false, true], 2.0 * sizes.r_max());
        let plan = Plan::new(grid.clone(), 0, 1).unwrap();
        let params = crate::insert::InsertParams {
            seed: 9,
            sizes: &sizes,
            insertion_fraction,
        };
        let store = crate::candidates::insert(&plan, &params).unwrap();
        // The brute force sees the f64 centres and ids that are written out.
        let p = store.survivors(&plan, |_| true).unwrap();
        let ctx = Context::new(&plan, &store, &Local, 0.0, 9).unwrap();
        assert_eq!(ctx.level_search().is_some(), levels, "{psd}");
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
        let kept = |states: &[u8]| {
            states
                .iter()
                .map(|s| s & state::DELETED == 0)
                .collect::<Vec<_>>()
        };
        assert_eq!(alive, kept(&states), "{psd} in {len:?}");
        // Algorithm 2, sequentially, from the largest count and from below
        // it (the first round then marks counts above its threshold).
        let count = |alive: &[bool], i: usize| conflicts[i].iter().filter(|&&j| alive[j]).count();
        let top = (0..n).map(|i| count(&vec![true; n], i)).max().unwrap();
        assert!(top > 4, "{psd}: {top}");
        for start in [None, Some(top as u32 / 2)] {
            let mut alive = vec![true; n];
            for m in (1..=start.map_or(top, |s| s as usize)).rev() {
                for &i in &order {
                    if alive[i] && count(&alive, i) >= m {
                        alive[i] = false;
                    }
                }
            }
            let mut states = vec![0u8; n];
            // The rounds' figures add up to what a pass over the deleted
            // candidates gives (their volume exactly, in fixed point).
            let (mut deleted, mut volume, mut last_pairs) = (0, 0, u64::MAX);
            min_overlaps::run(&ctx, &mut states, start, |round, _| {
                deleted += round.deleted;
                volume += round.deleted_volume;
                last_pairs = round.overlapping_pairs;
                Ok(())
            })
            .unwrap();
            assert_eq!(alive, kept(&states), "{psd}, start {start:?}");
            let gone: Vec<usize> = (0..n).filter(|&i| !alive[i]).collect();
            assert_eq!(deleted, gone.len() as u64, "{psd}");
            let box_volume = grid.volume();
            let expected: u128 = gone
                .iter()
                .map(|&i| crate::measure::volume_fixed(p.r(i), box_volume))
                .sum();
            assert_eq!(volume, expected, "{psd}");
            assert_eq!(last_pairs, 0, "{psd}");
            assert!(alive.iter().filter(|&&a| a).count() > 10);
        }
        // Priority, in brute-force rounds: every undecided sphere whose
        // (degree, priority) is below each undecided neighbour's is kept,
        // and its undecided neighbours go.
        let (mut undecided, mut alive) = (vec![true; n], vec![true; n]);
        while undecided.iter().any(|&u| u) {
            let degree: Vec<usize> = (0..n)
                .map(|i| conflicts[i].iter().filter(|&&j| undecided[j]).count())
                .collect();
            let key = |i: usize| (degree[i], rng::priority(9, p.id[i]));
            let chosen: Vec<usize> = (0..n)
                .filter(|&i| {
                    undecided[i]
                        && conflicts[i]
                            .iter()
                            .all(|&j| !undecided[j] || key(j) > key(i))
                })
                .collect();
            for &i in &chosen {
                undecided[i] = false;
                for &j in &conflicts[i] {
                    if undecided[j] {
                        (undecided[j], alive[j]) = (false, false);
                    }
                }
            }
        }
        let mut states = vec![0u8; n];
        priority::run(&ctx, &mut states, |_, _, _, _| Ok(())).unwrap();
        assert_eq!(alive, kept(&states), "{psd}, priority");
    }
}
