//! Algorithm 1 of the seed: visit particles in priority order; keep the
//! current one and delete every particle overlapping it beyond the
//! threshold. Equivalently: a particle is kept unless an earlier kept
//! particle overlaps it (a greedy maximal independent set).
//!
//! The candidates are decided in bands of the priority order (the top bits
//! of the priority hash, held in the spare bits of the state byte), band
//! after band. Deciding band b needs only the kept particles of earlier
//! bands and the undecided ones of band b itself: a neighbourhood is
//! gathered from those few, not from the twenty or so candidates per kept
//! sphere that the insertion drew. The result is the sequential one: every
//! particle of an earlier band comes first in the order.
//!
//! A kept particle deletes its later undecided neighbours of its band on
//! its rank itself, so they need no search: 1.09e6 searches instead of
//! 1.40e6 for the 1.19e6 candidates of `--box 100,100,100 --radius 1`.

use super::{as_atomic, load, set_bits, state, Context, Search, Verdict};
use crate::particles::CellRows;
use rayon::prelude::*;
use std::sync::atomic::Ordering;

/// The band takes the state bits above `BAND_SHIFT`: at most 32 bands.
const BAND_SHIFT: u32 = 3;
const MAX_BANDS: u64 = 1 << (8 - BAND_SHIFT);

/// The band of a state.
#[inline]
fn band(s: u8) -> u8 {
    s >> BAND_SHIFT
}

/// Runs algorithm 1 over the held candidates; `states` gets `DELETED` on
/// every candidate removed. Returns the halo exchange rounds used.
pub fn run(ctx: &Context, states: &mut [u8]) -> u64 {
    run_from(ctx, states, 0, 0, |_, _, _| Ok(())).expect("the callback does not fail")
}

/// Runs algorithm 1 from band `first_band` on, the earlier bands decided
/// in `states` (a resumed run: `DECIDED`, and `DELETED` on those removed;
/// the later bands' states clear) after `rounds` halo exchange rounds.
/// `after_band(band, rounds so far, states)` sees the states once each
/// band is decided (their bits above [`STATE_BITS`] are the bands' labels).
/// Returns the halo exchange rounds used in all.
pub fn run_from(
    ctx: &Context,
    states: &mut [u8],
    first_band: u8,
    mut rounds: u64,
    mut after_band: impl FnMut(u8, u64, &[u8]) -> crate::Result<()>,
) -> crate::Result<u64> {
    let bands = band_count(ctx);
    label_bands(ctx, states, bands);
    let alive = |s: u8| s & state::DELETED == 0;
    let owned = ctx.store.owned(ctx.plan);
    let alone = super::one_thread();
    for b in first_band..bands {
        rounds += ctx.decide(
            states,
            // Included rows only leave (deleted), and the rule reads every
            // conflict's state: the gather may slide.
            Search::Window,
            |s| alive(s) && band(s) == b,
            // Kept particles of earlier bands, and this band's own.
            |s| alive(s) && (s & state::DECIDED != 0 || band(s) == b),
            |_, id, conflicts, s| {
                let mine = ctx.priority(id);
                let mut waiting = None;
                for (j, idj) in conflicts.iter() {
                    let sj = load(s, j);
                    if alive(sj) && ctx.priority(idj) < mine {
                        if sj & state::DECIDED != 0 {
                            return Verdict::Delete;
                        }
                        waiting = Some(j);
                    }
                }
                if let Some(j) = waiting {
                    return Verdict::Wait(j);
                }
                // Kept: its undecided neighbours held here, all later (an
                // earlier one would have made it wait), are deleted now,
                // without a search of their own (their own rule could only
                // delete them too).
                for (j, _) in conflicts.iter() {
                    if owned.contains(&j) && load(s, j) & (state::DELETED | state::DECIDED) == 0 {
                        set_bits(
                            &s[j],
                            state::DECIDED | state::DELETED,
                            alone,
                            Ordering::Relaxed,
                        );
                    }
                }
                Verdict::Keep
            },
        );
        after_band(b, rounds, states)?;
    }
    states.par_iter_mut().for_each(|s| *s &= STATE_BITS);
    Ok(rounds)
}

/// The bits of a state that are not the band's label.
pub const STATE_BITS: u8 = (1u8 << BAND_SHIFT) - 1;

/// The number of bands: the power of two at or below the square root of
/// the mean candidates per cell, where a gather's kept spheres and its
/// band's candidates cost about the same: 2 at insertion fraction 5, 4 at
/// 20. Each band sweeps the store again, so once the store outgrows the
/// caches fewer bands did better: 9 % less deletion with 2 than with 4 at
/// 1.7e8 candidates on one process, no difference at 1.2e6 (the README).
/// It changes the work, never the result, but it is the same on every
/// rank since the band bits travel with the halo states.
pub fn band_count(ctx: &Context) -> u8 {
    let owned = ctx.store.owned(ctx.plan).len() as u64;
    let candidates = ctx.comm.sum_u64(owned) as f64;
    let cells = ctx.plan.grid.cells() as f64;
    let root = ((candidates / cells).sqrt().round() as u64).clamp(1, MAX_BANDS);
    (1u64 << root.ilog2()) as u8
}

/// Writes every held candidate's band (of `bands`) into its state.
fn label_bands(ctx: &Context, states: &mut [u8], bands: u8) {
    let bits = bands.trailing_zeros();
    let shared = as_atomic(states);
    (0..ctx.plan.local_cells())
        .into_par_iter()
        .with_min_len(256)
        .for_each(|c| {
            for i in ctx.store.cell(c) {
                let hash = ctx.priority(ctx.store.id(ctx.plan, c, i)).0;
                let b = hash.checked_shr(64 - bits).unwrap_or(0) as u8;
                // Each row is written by its own cell's task only: a
                // plain store.
                let s = load(shared, i);
                shared[i].store(s | b << BAND_SHIFT, Ordering::Relaxed);
            }
        });
}
