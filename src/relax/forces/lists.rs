//! Candidate lists kept between force passes: the prefilter's result,
//! taken with a skin, reused while no held particle has moved far enough
//! to bring a pair from outside the list into contact.
//!
//! A pass that builds the lists runs the single-precision prefilter with
//! its slack widened by [`SKIN`] of the contact distance and keeps, per
//! owned particle, the candidates it passes (in candidate order). The
//! single-precision columns of that pass stay as the reference centres.
//! A later pass may use the lists instead of the prefilter while twice the
//! largest displacement of a held particle since the build (measured
//! against the reference, with its rounding) stays below `SKIN` times the
//! smallest contact distance: a pair missing from a list was then at least
//! `(1 + SKIN)` contacts apart and is still beyond contact. The exact test
//! of every listed candidate then decides, so the forces are the same bits
//! with or without the lists, and the choice (made per rank, from local
//! data) changes nothing but the time.
//!
//! A re-bin (new store order) or a new growth factor invalidates the
//! lists; so does a build that would hold more than [`MAX_PER_SPHERE`]
//! entries per owned sphere on average (the kernel then runs without them
//! until the next re-bin), which bounds their memory.

use super::*;

/// Extra reach of a list, relative to the contact distance.
pub(super) const SKIN: f64 = 0.2;

/// Largest average list length per owned sphere (4 bytes each, plus a
/// 2-byte count): beyond it the lists are not kept.
pub const MAX_PER_SPHERE: f64 = 9.5;

/// Bytes the lists may hold per owned sphere (see
/// [`crate::relax::bytes_per_sphere`]).
pub const BYTES_PER_SPHERE: f64 = 4.0 * MAX_PER_SPHERE + 2.0;

/// The candidates of the particles of one row of owned cells.
#[derive(Clone, Default)]
pub(super) struct RowList {
    /// Candidates per particle of the row, in store order.
    pub(super) counts: Vec<u16>,
    /// The candidates, particle after particle.
    pub(super) entries: Vec<u32>,
}

/// The lists of every row of owned cells, and what they were built for.
#[derive(Clone, Default)]
pub(crate) struct Lists {
    pub(super) rows: Vec<RowList>,
    /// The lists hold every candidate within `(1 + SKIN)` contacts of the
    /// reference centres (the single-precision columns).
    pub(super) valid: bool,
    /// Growth factor they were built at.
    pub(super) scale: f64,
    /// A build overflowed the budget: none until the next re-bin.
    pub(super) refused: bool,
    /// Never build lists (the test that they change no bit).
    pub(crate) disabled: bool,
    /// Force passes that reused the lists (kept across re-bins).
    pub(crate) reused: u64,
}

impl Lists {
    /// Frees the lists (a re-bin: the store order changes).
    pub(crate) fn clear(&mut self) {
        *self = Lists {
            reused: self.reused,
            disabled: self.disabled,
            ..Lists::default()
        };
    }

    /// Whether the lists may replace the prefilter for `law`: built at its
    /// growth factor, and no held particle has moved more than half the
    /// skin since (see the module's doc).
    pub(super) fn usable(
        &self,
        law: &PairLaw,
        single: &Single,
        pos: &[[f64; 3]],
        geo: &Geometry,
    ) -> bool {
        if !self.valid || self.scale != law.scale || single.x.len() != pos.len() + 8 {
            return false;
        }
        let contact_min = 2.0 * geo.r_min * geo.scale * geo.inflate;
        // Rounding of the reference (a few ulps of the largest coordinate).
        let reach = (0..3)
            .map(|k| law.image.len[k] + law.origin[k].abs())
            .fold(0.0f64, f64::max);
        let rounding = 4.0 * reach * f32::EPSILON as f64;
        let allowed = 0.5 * SKIN * contact_min - rounding;
        if allowed <= 0.0 {
            return false;
        }
        let o = law.origin;
        let worst = pos
            .par_iter()
            .enumerate()
            .with_min_len(8192)
            .map(|(i, p)| {
                let r = [single.x[i], single.y[i], single.z[i]];
                let d = [0, 1, 2].map(|k| law.image.fold(k, p[k] - o[k] - r[k] as f64));
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            })
            .reduce(|| 0.0, f64::max);
        worst < allowed * allowed
    }

    /// Takes the rows' lists of a build, or refuses them when they hold
    /// more than the budget for `owned` spheres.
    pub(super) fn accept(&mut self, owned: usize, scale: f64) {
        let entries: usize = self.rows.iter().map(|r| r.entries.len()).sum();
        let overflow = self.rows.iter().any(|r| r.counts.contains(&u16::MAX));
        if overflow || entries as f64 > MAX_PER_SPHERE * owned.max(1) as f64 {
            self.clear();
            self.refused = true;
        } else {
            self.valid = true;
            self.scale = scale;
        }
    }
}
