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
mod resolve;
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

/// What a deletion rule makes of a candidate from its conflicts' states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Delete,
    Keep,
    /// Not yet: it depends on the undecided candidate at this row (one of
    /// them, if several).
    Wait(usize),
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
    /// [`Context::decide_cells`] with one radius on the single grid reads
    /// every searched row in place, in priority order ([`resolve`]).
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
    /// cells when [`crate::levels::Levels::choose`] picks more than one
    /// and they gain at least `least` ([`levels::least_gain`]).
    /// Collective.
    pub fn new(
        plan: &'a Plan,
        store: &'a Candidates,
        comm: &'a dyn Comm,
        threshold: f64,
        seed: u64,
        least: f64,
    ) -> crate::Result<Self> {
        let mut ctx = Self::single(plan, store, comm, threshold, seed);
        ctx.levels = LevelSearch::new(plan, comm, store, least)?;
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
    /// `rule(row, id, conflicts, states)`, which deletes, keeps or waits
    /// for an undecided pending neighbour ([`Verdict`]), from the conflicts
    /// among the candidates for which `include(state)` holds (every pending
    /// one among them), found as `search` says. Decided candidates get
    /// `DECIDED` (and `DELETED`). Returns the number of halo exchange rounds.
    pub fn decide(
        &self,
        states: &mut [u8],
        search: Search,
        pending: impl Fn(u8) -> bool + Sync,
        include: impl Fn(u8) -> bool + Sync,
        rule: impl Fn(usize, u64, Conflicts, &[AtomicU8]) -> Verdict + Sync,
    ) -> u64 {
        let open = |s: u8| pending(s) && s & state::DECIDED == 0;
        let work = self.owned_cells_where(|i| open(states[i]));
        self.decide_cells(work, states, search, pending, include, rule, |_| ())
    }

    /// [`Self::decide`] where `work` (ascending) are the owned cells that
    /// hold a pending candidate, already known. `ahead(row)` hears of rows
    /// a search is about to read, where visits are ordered ahead (a hint:
    /// the rule may ask for the lines of its own arrays there).
    #[allow(clippy::too_many_arguments)]
    pub fn decide_cells(
        &self,
        mut work: Vec<u32>,
        states: &mut [u8],
        search: Search,
        pending: impl Fn(u8) -> bool + Sync,
        include: impl Fn(u8) -> bool + Sync,
        rule: impl Fn(usize, u64, Conflicts, &[AtomicU8]) -> Verdict + Sync,
        ahead: impl Fn(usize) + Sync,
    ) -> u64 {
        let open = |s: u8| pending(s) && s & state::DECIDED == 0;
        let alone = one_thread();
        // The gather tests every neighbouring row: by table, without a branch.
        let included: [bool; 256] = std::array::from_fn(|s| include(s as u8));
        // In priority order where a single row can be searched in place,
        // and depth first where one thread decides alone (see [`resolve`]).
        let in_order = match (search, self.levels.is_none()) {
            (Search::InPlace, true) => self.store.radius.uniform(),
            _ => None,
        };
        let owned = self.store.owned(self.plan);
        let mut rounds = 0;
        loop {
            rounds += 1;
            loop {
                let shared = as_atomic(states);
                let included = |i: usize| included[load(shared, i) as usize];
                let open_row = |i: usize| open(load(shared, i));
                // A decision is final: released with its state, so that what
                // the rule wrote before (algorithm 2's counts) is seen by
                // whoever acquires the state.
                let settle = |i: usize, verdict: Verdict| {
                    let bits = state::DECIDED
                        | match verdict {
                            Verdict::Delete => state::DELETED,
                            _ => 0,
                        };
                    set_bits(&shared[i], bits, alone, Ordering::Release);
                };
                // Sweeps in memory order (cache-friendly), decisions written
                // in place. A rule decides only from earlier neighbours that
                // are already decided, and those never change again, so a
                // state read too early only postpones a decision to the next
                // sweep: the result is the sequential one whatever the
                // thread timing.
                let chunk = (work.len() / (8 * rayon::current_num_threads()).max(1)).clamp(1, 4096);
                let decided: usize = work
                    .par_chunks(chunk)
                    .map_init(
                        || (Neighbourhood::default(), resolve::Stack::default()),
                        |(nb, stack), part| {
                            if let Some(r) = in_order {
                                let rule =
                                    |i, id, conflicts: Conflicts| rule(i, id, conflicts, shared);
                                // Another thread may be deciding a row of
                                // another part: only a thread alone follows
                                // waits out of its part.
                                let resolvable = |j: usize| owned.contains(&j) && open_row(j);
                                return self.decide_part(
                                    stack, part, shared, r, alone, included, resolvable, rule,
                                    settle, &ahead,
                                );
                            }
                            let mut n = 0;
                            for &c in part {
                                self.visit_cell(
                                    nb,
                                    c as usize,
                                    search,
                                    included,
                                    open_row,
                                    |i, id, conflicts| match rule(i, id, conflicts, shared) {
                                        Verdict::Wait(_) => {}
                                        verdict => {
                                            settle(i, verdict);
                                            n += 1;
                                        }
                                    },
                                );
                            }
                            n
                        },
                    )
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
mod tests;
