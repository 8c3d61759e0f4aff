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
//! lists. A row of cells holds at most [`MAX_PER_SPHERE`] entries per
//! sphere (and [`ROW_ROOM`]), which bounds their memory: a row whose lists
//! do not fit finds its candidates by the exact test in the passes that
//! reuse the others' lists.

use super::*;

/// Extra reach of a list, relative to the contact distance.
pub(super) const SKIN: f64 = 0.2;

/// Largest average list length per owned sphere (4 bytes each, plus a
/// 2-byte count): beyond it a row's lists are not kept. Why 11: late in a
/// descent to 0.60 the mean list length reaches about 9.5 per sphere, and
/// some rows of cells hold more than the mean. With 9.5 and rows of 416
/// cells (as at radius 0.001 of the box) up to 360 of 1760 rows
/// overflowed and ran the exact test (77 s against 62 s with 11, the same
/// 363 iterations); `relax::tests::long_rows_fit_their_list_budget`.
pub const MAX_PER_SPHERE: f64 = 11.0;

/// Bytes the lists may hold per owned sphere, the rows' extra room aside
/// (see [`crate::relax::bytes_per_sphere`]).
pub const BYTES_PER_SPHERE: f64 = 4.0 * MAX_PER_SPHERE + 2.0;

/// Entries each row of cells may hold beyond its share of the budget (one
/// particle's candidates are written before they are counted).
pub(super) const ROW_ROOM: usize = 128;

/// The entries a row of `members` particles may hold.
pub(super) fn row_room(members: usize) -> usize {
    (MAX_PER_SPHERE * members as f64).ceil() as usize + ROW_ROOM
}

/// The lists of every owned particle, and what they were built for: one
/// buffer of entries (each row of cells its own stretch of it, at the
/// budget, so nothing grows or moves while the rows are built in
/// parallel) and one count per owned particle.
#[derive(Clone, Default)]
pub(crate) struct Lists {
    /// The candidates (u32, two per word), particle after particle within
    /// each row's stretch. Words, so that a re-bin can use the buffer as
    /// its scratch ([`Lists::take_buffer`]).
    pub(super) entries: Vec<u64>,
    /// Candidates per owned particle, in store order.
    pub(super) counts: Vec<u16>,
    /// The lists hold every candidate within `(1 + SKIN)` contacts of the
    /// reference centres (the single-precision columns).
    pub(super) valid: bool,
    /// Growth factor they were built at.
    pub(super) scale: f64,
    /// Per row of cells: its lists fit its stretch at the last build (a
    /// row that did not fit finds its candidates by the exact test in the
    /// passes that reuse the others).
    pub(super) row_ok: Vec<bool>,
    /// Every row overflowed at a build: none until the next re-bin.
    pub(super) refused: bool,
    /// Never build lists (the test that they change no bit).
    pub(crate) disabled: bool,
    /// Force passes that reused the lists (kept across re-bins).
    pub(crate) reused: u64,
    /// Force passes that built them (kept across re-bins).
    pub(crate) builds: u64,
    /// Rows of cells whose lists did not fit their stretch, summed over
    /// the builds (kept across re-bins).
    pub(crate) rows_over: u64,
    /// The largest squared displacement of an owned particle since the
    /// reference, as the last FIRE step measured it (taken by the next
    /// [`Lists::usable`]).
    pub(crate) moved_owned: Option<f64>,
}

impl Lists {
    /// Frees the lists (a re-bin: the store order changes).
    pub(crate) fn clear(&mut self) {
        *self = Lists {
            reused: self.reused,
            builds: self.builds,
            rows_over: self.rows_over,
            disabled: self.disabled,
            ..Lists::default()
        };
    }

    /// Mean list length per owned particle at the last build.
    pub(crate) fn mean_length(&self) -> f64 {
        let total: u64 = self.counts.iter().map(|&c| u64::from(c)).sum();
        total as f64 / self.counts.len().max(1) as f64
    }

    /// Room for a build: at least `entries` slots and `owned` counts (the
    /// buffers are kept and grown exactly, so a build after a re-bin costs
    /// no fresh pages). Fallible.
    pub(super) fn prepare(&mut self, entries: usize, owned: usize) -> crate::Result<()> {
        const WHAT: &str = "relaxation (candidate lists)";
        self.valid = false;
        let words = entries.div_ceil(2);
        if self.entries.len() < words {
            crate::error::try_resize(&mut self.entries, words, 0, WHAT)?;
        }
        crate::error::try_resize(&mut self.counts, owned, 0, WHAT)
    }

    /// Ends the lists (a re-bin: the store order changes) and lends their
    /// entry buffer, its words stale, to the caller.
    pub(crate) fn take_buffer(&mut self) -> Vec<u64> {
        let words = std::mem::take(&mut self.entries);
        let counts = std::mem::take(&mut self.counts);
        self.clear();
        self.counts = counts;
        words
    }

    /// Words the entry buffer holds (built or lent, valid or not).
    pub(crate) fn buffer_words(&self) -> usize {
        self.entries.len()
    }

    /// Takes back a buffer (any contents) for the next build.
    pub(crate) fn give_buffer(&mut self, words: Vec<u64>) {
        self.entries = words;
    }

    /// Whether the lists may replace the prefilter for `law`: built at its
    /// growth factor, and no held particle has moved more than half the
    /// skin since (see the module's doc). The owned particles' largest
    /// displacement is taken from the step that moved them when it
    /// measured it ([`Lists::moved_owned`]); the others' is measured here.
    pub(super) fn usable(
        &mut self,
        law: &PairLaw,
        single: &Single,
        pos: &[[f64; 3]],
        owned: Range<usize>,
        geo: &Geometry,
    ) -> bool {
        let moved_owned = self.moved_owned.take();
        if !self.valid || self.scale != law.scale || !single.is_reference_for(pos.len()) {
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
        let measure = |range: Range<usize>| {
            pos[range.clone()]
                .par_iter()
                .zip(range)
                .with_min_len(8192)
                .map(|(p, i)| single.moved2(&law.image, law.origin, i, p))
                .reduce(|| 0.0, f64::max)
        };
        let worst = match moved_owned {
            Some(w) => w
                .max(measure(0..owned.start))
                .max(measure(owned.end..pos.len())),
            None => measure(0..pos.len()),
        };
        worst < allowed * allowed
    }

    /// Ends a build: `row_ok` tells which rows fit their stretch. Refused
    /// (until the next re-bin) when none did.
    pub(super) fn accept(&mut self, row_ok: Vec<bool>, scale: f64) {
        self.builds += 1;
        self.rows_over += row_ok.iter().filter(|&&ok| !ok).count() as u64;
        if row_ok.iter().any(|&ok| ok) {
            self.row_ok = row_ok;
            self.valid = true;
            self.scale = scale;
        } else {
            self.clear();
            self.refused = true;
        }
    }
}

impl Single {
    /// The columns are those of the `held` particles of the store (they are
    /// the lists' reference when the lists are valid).
    pub(crate) fn is_reference_for(&self, held: usize) -> bool {
        self.x.len() == held + 8
    }

    /// Columns of the given centres (tests of the step's measures; one
    /// radius, eight far spare entries).
    #[cfg(test)]
    pub(crate) fn of_columns(mut x: Vec<f32>, mut y: Vec<f32>, mut z: Vec<f32>) -> Self {
        for c in [&mut x, &mut y, &mut z] {
            c.extend([f32::MAX / 4.0; 8]);
        }
        Single {
            x,
            y,
            z,
            r: Vec::new(),
        }
    }

    /// The three single-precision columns (x, y, z).
    pub(crate) fn columns(&self) -> [&[f32]; 3] {
        [&self.x, &self.y, &self.z]
    }

    /// The squared displacement of held particle `i`, now at `p`, from its
    /// single-precision centre (relative to `origin`), under `image`.
    #[inline(always)]
    pub(crate) fn moved2(&self, image: &MinImage, origin: [f64; 3], i: usize, p: &[f64; 3]) -> f64 {
        let r = [self.x[i], self.y[i], self.z[i]];
        let d = [0, 1, 2].map(|k| image.fold(k, p[k] - origin[k] - r[k] as f64));
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }
}
