//! Decisions in priority order where every search reads the store in
//! place (one radius, single grid: algorithm 2's rounds), and waits
//! resolved depth first where one thread decides alone.
//!
//! A sweep in memory order searched a candidate, found that it waits for
//! an earlier undecided neighbour, and searched it again in a later sweep;
//! or searched it only to learn that an earlier neighbour, visited later,
//! decides it. On algorithm 2's rounds those were 0.58 searches per
//! deletion on the README's box of 100 (1.58 in all). Here each part of
//! the work (up to 4096 consecutive cells) decides its open candidates in
//! priority order, so that a neighbour inside the part that decides a
//! candidate comes first; and, on one thread, a candidate that waits for
//! an earlier neighbour held on this rank (outside the part) gets
//! that neighbour searched and decided at once, the same way, and is then
//! decided from the conflicts it already found.
//!
//! The decisions are the sweep's: a rule decides only from decided earlier
//! neighbours, whatever the order of the visits. The neighbours waited for
//! have strictly earlier priorities, so a chain of waits cannot close on
//! itself; it is cut at [`MAX_DEPTH`], and a chain ending at a ghost or cut
//! leaves its candidates to the next sweep.

use super::neighbourhood::Conflicts;
use super::row_scan::{prefetch_search, RowScan};
use super::{Context, Verdict};
use crate::particles::CellRows;
use std::sync::atomic::AtomicU8;

/// How many visits ahead a search's first reads are asked for.
const AHEAD: usize = 12;

/// The longest chain of waits followed.
const MAX_DEPTH: usize = 64;

/// One thread's scratch: the chain of candidates waiting for the next,
/// each with the scan that found its conflicts, and a part's open
/// candidates in priority order.
#[derive(Default)]
pub(super) struct Stack {
    scans: Vec<RowScan>,
    rows: Vec<(usize, u64)>,
    open: Vec<(u8, u32, u32)>,
    order: Vec<(u32, u32)>,
}

impl Context<'_> {
    /// Decides the open candidates (`resolvable`: open and owned) of the
    /// cells `part`, all of radius `r`, following waits if `follow` (one
    /// thread alone), by `rule` from their conflicts
    /// among the rows `include` admits; `settle` records each decision,
    /// `rows_ahead` hears of the rows a search is about to read.
    /// Returns how many were decided (some outside `part`).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn decide_part(
        &self,
        stack: &mut Stack,
        part: &[u32],
        states: &[AtomicU8],
        r: f64,
        follow: bool,
        include: impl Fn(usize) -> bool + Copy,
        resolvable: impl Fn(usize) -> bool + Copy,
        rule: impl Fn(usize, u64, Conflicts) -> Verdict + Copy,
        settle: impl Fn(usize, Verdict) + Copy,
        rows_ahead: impl Fn(usize),
    ) -> usize {
        let (plan, store) = (self.plan, self.store);
        // Open rows in memory order, then by the top byte of their
        // priority's hash (a counting sort: the order of the visits only
        // changes the work, never a decision, so near enough is enough).
        let mut open = std::mem::take(&mut stack.open);
        let mut order = std::mem::take(&mut stack.order);
        open.clear();
        let mut starts = [0u32; 257];
        for &c in part {
            for i in store.cell(c as usize) {
                if resolvable(i) {
                    let byte = (self.priority(store.id(plan, c as usize, i)).0 >> 56) as u8;
                    starts[byte as usize + 1] += 1;
                    open.push((byte, i as u32, c));
                }
            }
        }
        for b in 0..256 {
            starts[b + 1] += starts[b];
        }
        order.clear();
        order.resize(open.len(), (0, 0));
        for &(byte, i, c) in &open {
            let at = &mut starts[byte as usize];
            order[*at as usize] = (i, c);
            *at += 1;
        }
        let mut decided = 0;
        // The visits jump about a part: what each search reads first is
        // asked for ahead, in two steps (where a line's rows lie, then
        // the rows).
        let ahead = |k: usize, stage: u8| {
            if let Some(&(_, c)) = order.get(k) {
                prefetch_search(plan, store, states, c as usize, stage, &rows_ahead);
            }
        };
        for (k, &(i, c)) in order.iter().enumerate() {
            ahead(k + 2 * AHEAD, 0);
            ahead(k + AHEAD, 1);
            let (i, c) = (i as usize, c as usize);
            if resolvable(i) {
                let resolvable = |j: usize| follow && resolvable(j);
                decided += self.resolve(stack, i, c, r, include, resolvable, rule, settle);
            }
        }
        (stack.open, stack.order) = (open, order);
        decided
    }

    /// Decides `first` (open and owned, in local cell `c`), after the
    /// candidates it waits for that `resolvable` admits, depth first.
    /// Returns how many candidates were decided.
    #[allow(clippy::too_many_arguments)]
    fn resolve(
        &self,
        stack: &mut Stack,
        first: usize,
        c: usize,
        r: f64,
        include: impl Fn(usize) -> bool,
        resolvable: impl Fn(usize) -> bool,
        rule: impl Fn(usize, u64, Conflicts) -> Verdict,
        settle: impl Fn(usize, Verdict),
    ) -> usize {
        let (plan, store) = (self.plan, self.store);
        stack.rows.clear();
        let mut decided = 0;
        let (mut next, mut cell) = (first, c);
        loop {
            let depth = stack.rows.len();
            if stack.scans.len() == depth {
                stack.scans.push(RowScan::default());
            }
            let id = store.id(plan, cell, next);
            stack.scans[depth].conflicts(plan, store, cell, next, &include, &self.reach, r);
            stack.rows.push((next, id));
            // Decide from the top down until the top waits for another.
            loop {
                let Some(&(i, id)) = stack.rows.last() else {
                    return decided;
                };
                let top = stack.rows.len() - 1;
                match rule(i, id, stack.scans[top].found()) {
                    Verdict::Wait(j) => {
                        if stack.rows.len() == MAX_DEPTH || !resolvable(j) {
                            return decided;
                        }
                        (next, cell) = (j, store.cell_of(j));
                        break;
                    }
                    verdict => {
                        settle(i, verdict);
                        decided += 1;
                        stack.rows.pop();
                    }
                }
            }
        }
    }
}
