//! The force kernel for wide size distributions: candidates found through
//! levels of cells ([`crate::levels`]) and kept in lists with a skin.
//!
//! A pass that builds the lists indexes the held particles by levels of
//! cells, with single-precision columns of their centres and radii in that
//! order, so that a particle's candidates of each level are runs of the
//! columns (the cells of that level within its own reach, widened by the
//! skin). The single-precision prefilter of the single grid's kernel keeps
//! those within `(1 + SKIN)` contacts, and the list of each owned particle
//! holds them (as store positions, in level order). Later passes reuse the
//! lists while no held particle has moved more than `SKIN` of its own
//! (grown, inflated) radius since the build (measured against the columns
//! of the build, with their rounding): a pair left out was at least
//! `(1 + SKIN)` contacts apart, and the two moves together cannot close the
//! skin of both. The exact sums read the store's centres and radii in
//! place (no copy in level order is kept), for the owned particles in
//! store order: cell after cell of the single grid, so that consecutive
//! particles read the same few cells of the store.
//!
//! The pair sums are exact fixed-point sums, whose result does not depend
//! on the order of the list (level order is the rank's own), so a force's
//! bits depend on the set of touching pairs alone: the same on every rank, for
//! any thread count, whenever the lists are rebuilt (the choice is per
//! rank) and whatever the cells. A re-bin (new store) or a new growth
//! factor rebuilds them.

use super::*;
use crate::levels::{Index, Levels};

/// Extra reach of a list, relative to the contact distance of each pair
/// (and the move each particle may make, relative to its own radius).
/// 0.5: in alternating runs of the lognormal scene of the README, 0.4
/// rebuilt the lists at about one pass in four and took 10.0 s where 0.5
/// and 0.6 took 8.4-9.0 s; 0.6 fills the lists to 15 entries per sphere,
/// 0.7 overflows [`MAX_PER_SPHERE`].
const SKIN: f64 = 0.5;

/// Owned particles per parallel chunk (in store order).
const CHUNK: usize = 512;

/// The index and lists a pass with levels works on (kept from pass to
/// pass, freed at a re-bin).
#[derive(Clone, Default)]
pub(crate) struct Wide {
    /// The index of the held particles by level cells.
    index: Index,
    /// Single-precision columns in level order at the last build (the
    /// prefilter's, and the reference of the moves since).
    single: Single,
    /// The lists of each chunk of the owned particles (store order),
    /// particle after particle: store positions of the candidates, by id.
    lists: Vec<Vec<u32>>,
    /// List length of each owned particle, in store order.
    counts: Vec<u32>,
    /// The lists hold every pair within `(1 + SKIN)` contacts of the
    /// reference.
    valid: bool,
    /// The growth factor they were built at.
    scale: f64,
    /// The lists outgrew their budget: none until the next re-bin.
    refused: bool,
}

impl Wide {
    /// Frees the index and lists (a re-bin: the store changes).
    pub(crate) fn clear(&mut self) {
        *self = Wide::default();
    }
}

/// Largest average list length per owned sphere (4 bytes each): beyond it
/// the lists are not kept. With [`SKIN`] the scenes of the README fill
/// 10-14 (the most, 13.7, at 0.63 in a periodic lognormal box of 4).
const MAX_PER_SPHERE: f64 = 20.0;

/// Bytes per held sphere the index, the columns and the list lengths hold.
/// The kernel reads the store's centres, radii and ids in place, so it
/// keeps no copy of them.
pub const BYTES_PER_SPHERE: f64 = crate::levels::Index::BYTES_PER_POINT
    + 16.0 // single-precision columns
    + 4.0; // list length

/// Bytes per held sphere of the lists at [`MAX_PER_SPHERE`] (none are kept
/// without the skin).
pub const LIST_BYTES_PER_SPHERE: f64 = 4.0 * MAX_PER_SPHERE;

/// Computes the force on every owned particle into `work.force` with the
/// levels `levels` (particles of one radius each: never for one size).
pub(super) fn forces_levels(
    plan: &Plan,
    particles: &Particles,
    work: &mut Work,
    geo: &Geometry,
    seed: u64,
    levels: &Levels,
) -> crate::Result<Overlaps> {
    let Radii::PerParticle(radii) = &particles.radius else {
        unreachable!("levels need per-particle radii");
    };
    let law = PairLaw::for_pass(plan, geo);
    // Without the prefilter (which takes the skin) the exact test finds
    // the candidates at every pass (and so without lists, for the test
    // that they change no bit).
    let skin = if law.slack.is_some() && !work.lists.disabled {
        SKIN
    } else {
        0.0
    };
    let skin = if work.wide.refused { 0.0 } else { skin };
    let reuse = skin > 0.0 && usable(&work.wide, &law, &work.pos, radii);
    work.lists.reused += reuse as u64;
    if !reuse {
        build(
            plan,
            &work.pos,
            work.owned.len(),
            radii,
            &mut work.wide,
            &law,
            levels,
            skin,
        )?;
    }
    let wide = &mut work.wide;
    let owned = work.owned.clone();
    let o = owned.start;
    let fold = plan.grid.periodic.iter().any(|&p| p);
    let vel = &work.vel;
    let ids = &particles.id;
    let (order, index) = (&wide.index.order, &wide.index);
    let (store, single) = (
        Exact {
            pos: &work.pos,
            r: radii,
        },
        &wide.single,
    );
    let uppers: Vec<f64> = (0..levels.len()).map(|l| levels.upper(l)).collect();
    let reach_factor = law.scale * law.inflate * (1.0 + skin);
    let lists = &mut wide.lists;
    if skin == 0.0 {
        // Nothing to keep: each pass finds the candidates again.
        *lists = Vec::new();
    }
    if !reuse {
        lists.resize_with(owned.len().div_ceil(CHUNK), Vec::new);
    }
    // The owned particles in store order (cell after cell of the single
    // grid, whose cells keep a particle's neighbours close in memory: in
    // level order, the sums' reads of the store ran 1.5 times slower).
    let stats = work
        .force
        .par_chunks_mut(CHUNK)
        .zip(wide.counts.par_chunks_mut(CHUNK))
        .zip(lists.par_iter_mut())
        .enumerate()
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(runs, hits, built): &mut (Vec<(usize, usize)>, Vec<u32>, Vec<u32>),
             (chunk, ((out, cnt), list))| {
                let mut stats = Overlaps::default();
                built.clear();
                let mut at = 0;
                for (k, (f_out, count)) in out.iter_mut().zip(cnt.iter_mut()).enumerate() {
                    let i = o + chunk * CHUNK + k;
                    let (p, r0) = (store.pos[i], store.r[i]);
                    let ri = r0 * law.scale;
                    if !reuse {
                        // The candidates of every level (positions in
                        // level order, then in the store), by id.
                        runs.clear();
                        for (l, &upper) in uppers.iter().enumerate() {
                            index.runs(l, &p, (r0 + upper) * reach_factor, runs);
                        }
                        let room = runs.iter().map(|&(lo, hi)| hi - lo).sum::<usize>() + 8;
                        if hits.len() < room {
                            hits.resize(room, 0);
                        }
                        // Every position may be a hit (the particle itself
                        // too: it is dropped once in store positions).
                        let (slot, anyone) = (|q: usize| order[q] as usize, usize::MAX);
                        let n = if fold {
                            law.candidates_through::<false, true>(
                                store, slot, single, skin, runs, anyone, p, ri, hits,
                            )
                        } else {
                            law.candidates_through::<false, false>(
                                store, slot, single, skin, runs, anyone, p, ri, hits,
                            )
                        };
                        let mut kept = 0;
                        for m in 0..n {
                            let q = order[hits[m] as usize];
                            hits[kept] = q;
                            kept += (q as usize != i) as usize;
                        }
                        // In level order: the sums are exact in any order.
                        let n = kept;
                        built.extend_from_slice(&hits[..kept]);
                        *count = n as u32;
                    }
                    let n = *count as usize;
                    let found = if reuse {
                        &list[at..at + n]
                    } else {
                        &built[at..at + n]
                    };
                    at += n;
                    let (mut acc, worst, ends, coincident) =
                        law.sum_any::<false>(fold, store, found, p, ri);
                    if coincident {
                        let others = found.iter().map(|&q| {
                            let q = q as usize;
                            (store.pos[q], store.r[q], ids[q])
                        });
                        acc = law.tie_sum(p, r0, ids[i], others, seed);
                    }
                    let acc = law.with_weight(acc, r0, &p);
                    let f = acc.map(|x| x as f32);
                    let inv_m = 1.0 / super::super::fire::mass(r0, law.r_min);
                    let t = terms(&f, &vel[i - o], inv_m);
                    *f_out = f;
                    stats.max_overlap = stats.max_overlap.max(worst);
                    stats.pair_ends += ends;
                    stats.max_force2 = stats.max_force2.max(t[1]);
                    stats.max_vel2 = stats.max_vel2.max(t[2]);
                }
                if !reuse && skin > 0.0 {
                    // Built in the thread's buffer, kept at its length (and
                    // an eighth more, for the next builds): grown by
                    // doubling, the lists would hold up to twice that.
                    if list.capacity() < built.len() {
                        *list = Vec::new();
                        *list = Vec::with_capacity(built.len() + built.len() / 8);
                    }
                    list.clear();
                    list.extend_from_slice(built);
                }
                stats
            },
        )
        .reduce(Overlaps::default, Overlaps::merge);
    if !reuse {
        // Lists beyond their budget are not kept (the next passes find
        // their candidates again, until a re-bin).
        let entries: usize = wide.lists.iter().map(Vec::len).sum();
        let fits = entries as f64 <= MAX_PER_SPHERE * owned.len() as f64;
        if !fits {
            wide.refused = true;
            wide.lists = Vec::new();
        }
        wide.valid = skin > 0.0 && fits;
        wide.scale = law.scale;
        // Counted with the single grid's builds (for the progress lines).
        work.lists.builds += (skin > 0.0) as u64;
    }
    Ok(stats)
}

/// Whether the lists of `wide` still hold every pair that may touch under
/// `law`: built at its growth factor, and no held particle (store order,
/// centres `pos`, radii `radii`) has moved more than `SKIN` of its grown,
/// inflated radius since (measured against the single-precision
/// reference, with its rounding: a few ulps of the largest coordinate).
fn usable(wide: &Wide, law: &PairLaw, pos: &[[f64; 3]], radii: &[f64]) -> bool {
    let order = &wide.index.order;
    if !wide.valid || wide.scale != law.scale || order.len() != pos.len() {
        return false;
    }
    let cols = &wide.single;
    let reach = (0..3)
        .map(|k| law.image.len[k] + law.origin[k].abs())
        .fold(0.0f64, f64::max);
    let rounding = 4.0 * reach * f32::EPSILON as f64;
    let f = SKIN * law.scale * law.inflate;
    let o = law.origin;
    order
        .par_iter()
        .enumerate()
        .with_min_len(8192)
        .all(|(k, &i)| {
            let (p, r) = (pos[i as usize], radii[i as usize]);
            let q = [cols.x[k], cols.y[k], cols.z[k]];
            let d = [0, 1, 2].map(|a| law.image.fold(a, p[a] - o[a] - q[a] as f64));
            let allowed = f * r - rounding;
            allowed > 0.0 && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < allowed * allowed
        })
}

/// Indexes the held particles (centres `pos`, radii `radii`) by the
/// levels' cells (with the single-precision columns in that order when the
/// prefilter runs). The lists are rebuilt by the pass that follows.
#[allow(clippy::too_many_arguments)]
fn build(
    plan: &Plan,
    pos: &[[f64; 3]],
    owned: usize,
    radii: &[f64],
    wide: &mut Wide,
    law: &PairLaw,
    levels: &Levels,
    skin: f64,
) -> crate::Result<()> {
    wide.valid = false;
    let reach_factor = law.scale * law.inflate * (1.0 + skin);
    let grids = (0..levels.len())
        .map(|l| levels.grid(l, &plan.grid, reach_factor))
        .collect();
    wide.index.build(levels, grids, pos, |i| radii[i])?;
    if wide.counts.len() != owned {
        wide.counts = Vec::new();
        wide.counts = crate::error::try_filled(owned, 0u32, "relaxation (list lengths)")?;
    }
    if law.slack.is_some() {
        let order = Some(&wide.index.order[..]);
        wide.single
            .build_through(pos, Some(radii), order, law.origin, law.scale)?;
    }
    Ok(())
}
