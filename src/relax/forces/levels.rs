//! The force kernel for wide size distributions: candidates found through
//! levels of cells ([`crate::levels`]) and kept in lists with a skin.
//!
//! A pass that builds the lists indexes the held particles by levels of
//! cells and copies their centres into that order, so that a particle's
//! candidates of each level are runs of the copy (the cells of that level
//! within its own reach, widened by the skin). The single-precision
//! prefilter of the single grid's kernel keeps those within `(1 + SKIN)`
//! contacts, and the list of each owned particle holds them (as positions
//! in the copy) sorted by id. Later passes refresh the copy's centres and
//! reuse the lists while no held particle has moved more than `SKIN` of its
//! own (grown, inflated) radius since the build (measured against the
//! single-precision columns of the build, with their rounding): a pair left
//! out was at least `(1 + SKIN)` contacts apart, and the two moves together
//! cannot close the skin of both. The sums read the copy, whose order keeps
//! neighbours near in memory.
//!
//! The pair sums run over a particle's list in id order, so a force's bits
//! depend on the set of touching pairs alone: the same on every rank, for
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

/// Particles per parallel chunk (in level order).
const CHUNK: usize = 512;

/// The copies and lists a pass with levels works on (kept from pass to
/// pass, freed at a re-bin).
#[derive(Clone, Default)]
pub(crate) struct Wide {
    /// The index of the held particles by level cells.
    index: Index,
    /// Centres in level order (refreshed at every pass).
    pos: Vec<[f64; 3]>,
    /// Unscaled radii in level order.
    r: Vec<f64>,
    /// Ids in level order (the lists' order).
    id: Vec<u64>,
    /// Single-precision columns of the copy at the last build (the
    /// prefilter's, and the reference of the moves since).
    single: Single,
    /// Forces in level order (owned particles; zero for the ghosts).
    out: Vec<[f32; 3]>,
    /// Position in level order of each held particle (store order).
    at: Vec<u32>,
    /// The lists of each chunk of the level order, particle after
    /// particle: positions in the copy, by id.
    lists: Vec<Vec<u32>>,
    /// List length of each particle, in level order (0 for ghosts).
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
    /// Frees the copies and lists (a re-bin: the store changes).
    pub(crate) fn clear(&mut self) {
        *self = Wide::default();
    }
}

/// Largest average list length per owned sphere (4 bytes each): beyond it
/// the lists are not kept. With [`SKIN`] the scenes of the README fill
/// 10-14 (the most, 13.7, at 0.63 in a periodic lognormal box of 4).
const MAX_PER_SPHERE: f64 = 20.0;

/// Bytes per held sphere the copies, the index and the lists hold (the
/// lists at [`MAX_PER_SPHERE`]).
pub const BYTES_PER_SPHERE: f64 = crate::levels::Index::BYTES_PER_POINT
    + 24.0 // reference centres
    + 8.0 // radii
    + 8.0 // ids
    + 16.0 // single-precision columns
    + 12.0 // forces in level order
    + 4.0 // position in level order
    + 4.0 // list length
    + 4.0 * MAX_PER_SPHERE; // list entries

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
    let reuse = skin > 0.0 && usable(&mut work.wide, &law, &work.pos);
    work.lists.reused += reuse as u64;
    if !reuse {
        build(
            plan,
            particles,
            &work.pos,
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
    let (order, index, ids) = (&wide.index.order, &wide.index, &wide.id);
    let (copy, single) = (
        Exact {
            pos: &wide.pos,
            r: &wide.r,
        },
        &wide.single,
    );
    let uppers: Vec<f64> = (0..levels.len()).map(|l| levels.upper(l)).collect();
    let reach_factor = law.scale * law.inflate * (1.0 + skin);
    let lists = &mut wide.lists;
    if !reuse {
        lists.resize_with(wide.out.len().div_ceil(CHUNK), Vec::new);
    }
    let stats = wide
        .out
        .par_chunks_mut(CHUNK)
        .zip(wide.counts.par_chunks_mut(CHUNK))
        .zip(lists.par_iter_mut())
        .enumerate()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(runs, hits): &mut (Vec<(usize, usize)>, Vec<u32>), (chunk, ((out, cnt), list))| {
                let mut stats = Overlaps::default();
                if !reuse {
                    list.clear();
                }
                let mut at = 0;
                for (k, f_out) in out.iter_mut().enumerate() {
                    let j = chunk * CHUNK + k;
                    let i = order[j] as usize;
                    if !owned.contains(&i) {
                        *f_out = [0.0; 3];
                        cnt[k] = 0;
                        continue;
                    }
                    let (p, r0) = (copy.pos[j], copy.r[j]);
                    let ri = r0 * law.scale;
                    if !reuse {
                        // The candidates of every level, by id.
                        runs.clear();
                        for (l, &upper) in uppers.iter().enumerate() {
                            index.runs(l, &p, (r0 + upper) * reach_factor, runs);
                        }
                        let room = runs.iter().map(|&(lo, hi)| hi - lo).sum::<usize>() + 8;
                        if hits.len() < room {
                            hits.resize(room, 0);
                        }
                        let n = if fold {
                            law.candidates::<false, true>(copy, single, skin, runs, j, p, ri, hits)
                        } else {
                            law.candidates::<false, false>(copy, single, skin, runs, j, p, ri, hits)
                        };
                        let found = &mut hits[..n];
                        found.sort_unstable_by_key(|&q| ids[q as usize]);
                        list.extend_from_slice(found);
                        cnt[k] = n as u32;
                    }
                    let n = cnt[k] as usize;
                    let found = &list[at..at + n];
                    at += n;
                    let (mut acc, worst, ends, coincident) =
                        law.sum_any::<false>(fold, copy, found, p, ri);
                    if coincident {
                        let others = found.iter().map(|&q| {
                            let q = q as usize;
                            (copy.pos[q], copy.r[q], ids[q])
                        });
                        acc = law.tie_sum(p, r0, ids[j], others, seed);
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
    }
    let (out, at) = (&wide.out, &wide.at);
    work.force
        .par_iter_mut()
        .enumerate()
        .with_min_len(8192)
        .for_each(|(k, f)| *f = out[at[o + k] as usize]);
    Ok(stats)
}

/// Whether the lists of `wide` still hold every pair that may touch under
/// `law`: built at its growth factor, and no held particle (store order,
/// centres `pos`) has moved more than `SKIN` of its grown, inflated radius
/// since (measured against the single-precision reference, with its
/// rounding: a few ulps of the largest coordinate). The copies are
/// refreshed first, so the test reads the copies, the reference and the
/// radii in the same (level) order.
fn usable(wide: &mut Wide, law: &PairLaw, pos: &[[f64; 3]]) -> bool {
    if !wide.valid || wide.scale != law.scale || wide.at.len() != pos.len() {
        return false;
    }
    refresh(wide, pos);
    let cols = &wide.single;
    let reach = (0..3)
        .map(|k| law.image.len[k] + law.origin[k].abs())
        .fold(0.0f64, f64::max);
    let rounding = 4.0 * reach * f32::EPSILON as f64;
    let f = SKIN * law.scale * law.inflate;
    let o = law.origin;
    wide.pos
        .par_iter()
        .zip(wide.r.par_iter())
        .enumerate()
        .with_min_len(8192)
        .all(|(k, (p, &r))| {
            let q = [cols.x[k], cols.y[k], cols.z[k]];
            let d = [0, 1, 2].map(|a| law.image.fold(a, p[a] - o[a] - q[a] as f64));
            let allowed = f * r - rounding;
            allowed > 0.0 && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < allowed * allowed
        })
}

/// The copy's centres from the store's (`pos`), in level order.
fn refresh(wide: &mut Wide, pos: &[[f64; 3]]) {
    let order = &wide.index.order;
    wide.pos
        .par_iter_mut()
        .zip(order.par_iter())
        .with_min_len(8192)
        .for_each(|(p, &i)| *p = pos[i as usize]);
}

/// Indexes the held particles (centres `pos`) by the levels' cells, and
/// copies their centres and radii into that order (with the
/// single-precision columns when the prefilter runs). The lists are
/// rebuilt by the pass that follows.
fn build(
    plan: &Plan,
    particles: &Particles,
    pos: &[[f64; 3]],
    wide: &mut Wide,
    law: &PairLaw,
    levels: &Levels,
    skin: f64,
) -> crate::Result<()> {
    let Radii::PerParticle(radii) = &particles.radius else {
        unreachable!("levels need per-particle radii");
    };
    wide.valid = false;
    let reach_factor = law.scale * law.inflate * (1.0 + skin);
    let grids = (0..levels.len())
        .map(|l| levels.grid(l, &plan.grid, reach_factor))
        .collect();
    wide.index.build(levels, grids, pos, |i| radii[i])?;
    let n = pos.len();
    let what = "relaxation (level copies)";
    if wide.pos.len() != n {
        fn fresh<T: Clone>(v: &mut Vec<T>, n: usize, x: T, what: &str) -> crate::Result<()> {
            *v = Vec::new();
            *v = crate::error::try_filled(n, x, what)?;
            Ok(())
        }
        fresh(&mut wide.pos, n, [0.0; 3], what)?;
        fresh(&mut wide.r, n, 0.0, what)?;
        fresh(&mut wide.id, n, 0u64, what)?;
        fresh(&mut wide.out, n, [0.0f32; 3], what)?;
        fresh(&mut wide.at, n, 0u32, what)?;
        fresh(&mut wide.counts, n, 0u32, what)?;
    }
    let order = &wide.index.order;
    wide.pos
        .par_iter_mut()
        .zip(wide.r.par_iter_mut())
        .zip(wide.id.par_iter_mut())
        .zip(order.par_iter())
        .with_min_len(8192)
        .for_each(|(((p, r), id), &i)| {
            *p = pos[i as usize];
            *r = radii[i as usize];
            *id = particles.id[i as usize];
        });
    for (k, &i) in order.iter().enumerate() {
        wide.at[i as usize] = k as u32;
    }
    if law.slack.is_some() {
        wide.single
            .build_from(&wide.pos, Some(&wide.r), law.origin, law.scale)?;
    }
    Ok(())
}
