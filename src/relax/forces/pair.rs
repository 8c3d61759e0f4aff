//! The pair law of the force kernel: the distance tests (portable and AVX2,
//! single-precision prefilter with a slack) and the harmonic repulsion
//! summed in order.

use super::*;

/// For each 4-bit lane mask, the set lanes in order (then zeros): the
/// compaction table of [`PairLaw::hits_avx2`].
#[cfg(target_arch = "x86_64")]
pub(super) const COMPACT: [std::arch::x86_64::__m128i; 16] = {
    let mut t = [[0i32; 4]; 16];
    let mut m = 0;
    while m < 16 {
        let mut k = 0;
        let mut lane = 0;
        while lane < 4 {
            if m & (1 << lane) != 0 {
                t[m][k] = lane;
                k += 1;
            }
            lane += 1;
        }
        m += 1;
    }
    // SAFETY: [i32; 4] and __m128i have the same size, any bits are valid.
    unsafe { std::mem::transmute::<[[i32; 4]; 16], [std::arch::x86_64::__m128i; 16]>(t) }
};

/// For a group of `m` candidates (1 to 4), the lanes that hold one (all
/// bits set): the mask of [`PairLaw::sum_avx2`]'s partial groups.
#[cfg(target_arch = "x86_64")]
const VALID: [std::arch::x86_64::__m256d; 5] = {
    let mut t = [[0u64; 4]; 5];
    let mut m = 0;
    while m < 5 {
        let mut lane = 0;
        while lane < m {
            t[m][lane] = u64::MAX;
            lane += 1;
        }
        m += 1;
    }
    // SAFETY: [u64; 4] and __m256d have the same size, any bits are valid.
    unsafe { std::mem::transmute::<[[u64; 4]; 5], [std::arch::x86_64::__m256d; 5]>(t) }
};

/// The stiffness of a pair whose smaller (grown) radius is `r`:
/// [`super::super::fire::mass`] of that radius (from `inv_r_min`, the
/// inverse of the grown smallest radius), so `min(m_i, m_j)`.
///
/// Any positive weights have the same minima (no overlap), so the weights
/// only condition the descent. With a stiffness of 1 per pair, two large
/// (heavy) spheres pushing each other apart were the slowest mode by far
/// (frequency `1 / sqrt(m)`); weighted by the lighter partner's mass, every
/// sphere's frequency stays near that of the smallest with their ~12
/// contacts. One radius: the weight is exactly 1 (the mass's floor), so
/// equal spheres get the same bits as without it.
#[inline(always)]
pub(super) fn weight(r: f64, inv_r_min: f64) -> f64 {
    let t = 1.0 + r * inv_r_min;
    (t * t * 0.125).max(1.0)
}

/// The pair law: harmonic repulsion of the grown (`scale`), inflated spheres.
pub(super) struct PairLaw {
    pub(super) inflate: f64,
    pub(super) scale: f64,
    pub(super) r_min: f64,
    pub(super) image: MinImage,
    /// The corner the single-precision centres are relative to.
    pub(super) origin: [f64; 3],
    /// The relative slack of the single-precision prefilter (eight
    /// candidates at a time with AVX2), when the CPU has AVX2 and the box
    /// is not too many contact distances long ([`f32_slack`]); otherwise
    /// the exact test runs alone.
    pub(super) slack: Option<f64>,
    /// The CPU has AVX2 (the pair sums take four candidates at a time).
    pub(super) avx2: bool,
    /// Gravity: axis and the smallest sphere's weight (see
    /// [`super::super::Geometry`]).
    pub(super) gravity: Option<(usize, f64)>,
}

/// Relative slack of the single-precision prefilter's contact distance (at
/// least; wider for long boxes).
pub(super) const SLACK: f64 = 1e-3;
/// The widest slack worth a prefilter (beyond it the exact test runs alone).
pub(super) const SLACK_MAX: f64 = 0.05;

/// The exact data of the held particles: centres, and unscaled radii
/// (empty with one radius).
#[derive(Clone, Copy)]
pub(super) struct Exact<'a> {
    pub(super) pos: &'a [[f64; 3]],
    pub(super) r: &'a [f64],
}

impl PairLaw {
    /// The pair law of a force pass over `plan`'s grid at `geo`'s lengths:
    /// the prefilter where the CPU has AVX2 and the box allows it.
    pub(super) fn for_pass(plan: &Plan, geo: &Geometry) -> Self {
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2 = false;
        PairLaw {
            inflate: geo.inflate,
            scale: geo.scale,
            r_min: geo.r_min,
            image: MinImage::new(&plan.grid),
            origin: plan.grid.lo,
            slack: f32_slack(&plan.grid, geo).filter(|_| avx2),
            avx2,
            gravity: geo.gravity,
        }
    }

    /// The candidates of `runs` (but `me`) that may lie within the contact
    /// of the particle at `pi` (radius `ri`) widened by `widen` (relative),
    /// in order, into `hits`; returns how many. The single-precision
    /// prefilter where `self.slack` allows it (then a few beyond may pass
    /// too), else the exact test. `hits` has room for every candidate and
    /// eight more. Position `q` of the runs (and of `single`, `me` and the hits) is
    /// `exact`'s `slot(q)` (the identity in the store's order).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn candidates_through<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        slot: impl Fn(usize) -> usize,
        single: &Single,
        widen: f64,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        #[cfg(target_arch = "x86_64")]
        if let Some(slack) = self.slack {
            let slack = (1.0 + slack) * (1.0 + widen) - 1.0;
            // SAFETY: `slack` is set only when the CPU has AVX2; the
            // columns have eight spare entries, `hits` eight more.
            return unsafe { self.hits_f32::<MONO, FOLD>(single, slack, runs, me, pi, ri, hits) };
        }
        let _ = (single, widen);
        self.hits_scalar_through::<MONO, FOLD>(exact, slot, runs, me, pi, ri, hits)
    }

    /// [`PairLaw::sum`] (folded or not), four candidates at a time where
    /// the CPU has AVX2.
    #[inline(always)]
    pub(super) fn sum_any<const MONO: bool>(
        &self,
        folded: bool,
        exact: Exact,
        hits: &[u32],
        pi: [f64; 3],
        ri: f64,
    ) -> PairSum {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the CPU has it.
            return unsafe {
                if folded {
                    self.sum_avx2::<MONO, true>(exact, hits, pi, ri)
                } else {
                    self.sum_avx2::<MONO, false>(exact, hits, pi, ri)
                }
            };
        }
        if folded {
            self.sum::<MONO, true>(exact, hits, pi, ri)
        } else {
            self.sum::<MONO, false>(exact, hits, pi, ri)
        }
    }

    /// Force on the particle at `pi` (radius `ri`) from the candidates
    /// `hits` (a superset, in order, of those within the inflated contact,
    /// without the particle itself), its largest real overlap (relative),
    /// the overlapping pairs it is part of, and whether some candidate sits
    /// exactly on its centre (then the force needs [`PairLaw::slow`]).
    /// `FOLD`: separations under the minimum image. The candidates beyond
    /// contact add exact zeros, so any superset gives the same bits.
    #[inline(always)]
    pub(super) fn sum<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        hits: &[u32],
        pi: [f64; 3],
        ri: f64,
    ) -> PairSum {
        let inflate = self.inflate;
        let inv_r_min = self.inv_r_min();
        let delta = |q: usize| self.delta::<FOLD>(exact, q, pi);
        let contact_mono = 2.0 * ri * inflate;
        let mut acc = [0.0f64; 3];
        let mut nearest = f64::INFINITY;
        let mut worst = 0.0f64;
        let mut ends = 0u64;
        let mut zero = false;
        for &q in hits {
            let q = q as usize;
            let d = delta(q);
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let (sum, contact, rj) = if MONO {
                (2.0 * ri, contact_mono, ri)
            } else {
                let rj = exact.r[q] * self.scale;
                (ri + rj, (ri + rj) * inflate, rj)
            };
            let dist = d2.sqrt();
            let s = if d2 < contact * contact {
                contact / dist - 1.0
            } else {
                0.0
            };
            let s = if MONO {
                s
            } else {
                s * weight(ri.min(rj), inv_r_min)
            };
            acc[0] += s * d[0];
            acc[1] += s * d[1];
            acc[2] += s * d[2];
            zero |= d2 == 0.0;
            if MONO {
                nearest = nearest.min(dist);
            } else {
                worst = worst.max((sum - dist) / ri.min(rj));
            }
            ends += (dist < sum) as u64;
        }
        if MONO && nearest < 2.0 * ri {
            worst = (2.0 * ri - nearest) / ri;
        }
        (acc, worst, ends, zero)
    }

    /// [`PairLaw::sum`] with the separations, distances and pair factors of
    /// four candidates at a time in AVX2 (the same operations on each, so
    /// the same bits), and the force summed candidate by candidate in
    /// order.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sum_avx2<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        hits: &[u32],
        pi: [f64; 3],
        ri: f64,
    ) -> PairSum {
        use std::arch::x86_64::*;
        let p = [0, 1, 2].map(|k| _mm256_set1_pd(pi[k]));
        let len = [0, 1, 2].map(|k| {
            _mm256_set1_pd(if self.image.periodic[k] {
                self.image.len[k]
            } else {
                0.0
            })
        });
        let half = [0, 1, 2].map(|k| _mm256_set1_pd(self.image.half[k]));
        let neg_half = [0, 1, 2].map(|k| _mm256_set1_pd(-self.image.half[k]));
        let (inflate, one) = (_mm256_set1_pd(self.inflate), _mm256_set1_pd(1.0));
        let (rif, zero_v) = (_mm256_set1_pd(ri), _mm256_setzero_pd());
        let contact_mono = _mm256_set1_pd(2.0 * ri * self.inflate);
        let (inv_r_min, eighth) = (_mm256_set1_pd(self.inv_r_min()), _mm256_set1_pd(0.125));
        // A lane beyond the inflated contact (`d2 >= contact^2`) is then
        // beyond the real contact after rounding too (`sqrt(d2) > sum`), so
        // it neither counts as overlapping nor lowers `nearest` below `2 ri`
        // nor raises `worst` above 0; the pair term is `+0` or `-0`, and
        // adding either to a sum that started at `+0` changes no bit.
        let skip_far = self.inflate >= 1.0 + 1e-9;
        let mut acc = [0.0f64; 3];
        // The order-free figures stay in vectors (a minimum, a maximum, a
        // count and an any: the same values whatever the lane order); only
        // the force is summed lane by lane, in order.
        let mut nearest_v = _mm256_set1_pd(f64::INFINITY);
        let mut worst_v = zero_v;
        let mut ends = 0u64;
        let mut zero = false;
        for group in hits.chunks(4) {
            let m = group.len();
            let (mut xs, mut ys, mut zs, mut rs) = ([pi[0]; 4], [pi[1]; 4], [pi[2]; 4], [ri; 4]);
            for (l, &q) in group.iter().enumerate() {
                let pq = exact.pos[q as usize];
                xs[l] = pq[0];
                ys[l] = pq[1];
                zs[l] = pq[2];
                if !MONO {
                    rs[l] = exact.r[q as usize] * self.scale;
                }
            }
            let cols = [xs, ys, zs];
            let mut d = [zero_v; 3];
            for k in 0..3 {
                let mut dk = _mm256_sub_pd(p[k], _mm256_loadu_pd(cols[k].as_ptr()));
                if FOLD {
                    let down = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(dk, half[k]), len[k]);
                    let up = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(dk, neg_half[k]), len[k]);
                    dk = _mm256_add_pd(_mm256_sub_pd(dk, down), up);
                }
                d[k] = dk;
            }
            let d2 = _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])),
                _mm256_mul_pd(d[2], d[2]),
            );
            let rj = _mm256_loadu_pd(rs.as_ptr());
            let sum = if MONO {
                _mm256_add_pd(rif, rif)
            } else {
                _mm256_add_pd(rif, rj)
            };
            let contact = if MONO {
                contact_mono
            } else {
                _mm256_mul_pd(sum, inflate)
            };
            let valid = VALID[m];
            let inside = _mm256_cmp_pd::<_CMP_LT_OQ>(d2, _mm256_mul_pd(contact, contact));
            let pushing = _mm256_movemask_pd(_mm256_and_pd(inside, valid));
            // No lane within the inflated contact: every term is an exact
            // zero, no lane overlaps, none is coincident, and none is the
            // nearest that matters (see `skip_far`), so the group changes
            // no bit and is skipped (most groups, late in a descent).
            if skip_far && pushing == 0 {
                continue;
            }
            let dist = _mm256_sqrt_pd(d2);
            let mut s = _mm256_sub_pd(_mm256_div_pd(contact, dist), one);
            if !MONO {
                // `weight` of the smaller radius, lane by lane.
                let t = _mm256_add_pd(one, _mm256_mul_pd(_mm256_min_pd(rif, rj), inv_r_min));
                let w = _mm256_max_pd(_mm256_mul_pd(_mm256_mul_pd(t, t), eighth), one);
                s = _mm256_mul_pd(s, w);
            }
            let s = _mm256_and_pd(inside, s);
            let f = [0, 1, 2].map(|k| _mm256_mul_pd(s, d[k]));
            let mut out = [[0.0f64; 4]; 3];
            for k in 0..3 {
                _mm256_storeu_pd(out[k].as_mut_ptr(), f[k]);
            }
            // In lane order; a lane beyond the contact adds an exact zero.
            let [fx, fy, fz] = out;
            for ((x, y), z) in fx.iter().zip(&fy).zip(&fz).take(m) {
                acc[0] += x;
                acc[1] += y;
                acc[2] += z;
            }
            zero |= _mm256_movemask_pd(_mm256_and_pd(
                _mm256_cmp_pd::<_CMP_EQ_OQ>(d2, zero_v),
                valid,
            )) != 0;
            if MONO {
                let far = _mm256_set1_pd(f64::INFINITY);
                nearest_v = _mm256_min_pd(nearest_v, _mm256_blendv_pd(far, dist, valid));
            } else {
                let w = _mm256_div_pd(_mm256_sub_pd(sum, dist), _mm256_min_pd(rif, rj));
                worst_v = _mm256_max_pd(worst_v, _mm256_and_pd(valid, w));
            }
            let near = _mm256_cmp_pd::<_CMP_LT_OQ>(dist, sum);
            ends += _mm256_movemask_pd(_mm256_and_pd(near, valid)).count_ones() as u64;
        }
        let lanes = |v: __m256d| {
            let mut t = [0.0f64; 4];
            _mm256_storeu_pd(t.as_mut_ptr(), v);
            t
        };
        let nearest = lanes(nearest_v).into_iter().fold(f64::INFINITY, f64::min);
        let mut worst = lanes(worst_v).into_iter().fold(0.0f64, f64::max);
        if MONO && nearest < 2.0 * ri {
            worst = (2.0 * ri - nearest) / ri;
        }
        (acc, worst, ends, zero)
    }

    /// The candidates of `runs` (but `me`) within the inflated contact of
    /// the particle at `pi` (radius `ri`), in order, into `hits`; returns
    /// how many. The exact test.
    #[inline(always)]
    pub(super) fn hits_scalar<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        self.hits_scalar_through::<MONO, FOLD>(exact, |q| q, runs, me, pi, ri, hits)
    }

    /// [`PairLaw::hits_scalar`] over runs of another order: position `q`
    /// is `exact`'s `slot(q)` (the hits are positions of the runs).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn hits_scalar_through<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        slot: impl Fn(usize) -> usize,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        let contact_mono = 2.0 * ri * self.inflate;
        let c2_mono = contact_mono * contact_mono;
        let mut n = 0;
        for q in runs.iter().flat_map(|&(lo, hi)| lo..hi) {
            let d2 = self.d2::<FOLD>(exact, slot(q), pi);
            let c2 = if MONO {
                c2_mono
            } else {
                let c = (ri + exact.r[slot(q)] * self.scale) * self.inflate;
                c * c
            };
            hits[n] = q as u32;
            n += ((d2 < c2) & (q != me)) as usize;
        }
        n
    }

    /// The separation of the particle at `pi` from candidate `q` (folded
    /// to the minimum image when `FOLD`).
    #[inline(always)]
    pub(super) fn delta<const FOLD: bool>(&self, exact: Exact, q: usize, pi: [f64; 3]) -> [f64; 3] {
        let pq = exact.pos[q];
        let mut d = [pi[0] - pq[0], pi[1] - pq[1], pi[2] - pq[2]];
        if FOLD {
            for (k, x) in d.iter_mut().enumerate() {
                *x = self.image.fold(k, *x);
            }
        }
        d
    }

    /// The squared separation of the particle at `pi` from candidate `q`.
    #[inline(always)]
    pub(super) fn d2<const FOLD: bool>(&self, exact: Exact, q: usize, pi: [f64; 3]) -> f64 {
        let d = self.delta::<FOLD>(exact, q, pi);
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// The candidates of `runs` (but `me`) that may lie within the inflated
    /// contact of the particle at `pi` (radius `ri`), eight at a time in
    /// single precision with a slack: every candidate the exact test keeps,
    /// in order, and perhaps a few just beyond (their force is zero). Same
    /// result on every rank and thread count (it depends on the data only).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn hits_f32<const MONO: bool, const FOLD: bool>(
        &self,
        cols: &Single,
        slack: f64,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        use std::arch::x86_64::*;
        let widen = self.inflate * (1.0 + slack);
        let contact_mono = 2.0 * ri * widen;
        let c2m = _mm256_set1_ps((contact_mono * contact_mono) as f32);
        let p = [0, 1, 2].map(|k| _mm256_set1_ps((pi[k] - self.origin[k]) as f32));
        let len = [0, 1, 2].map(|k| {
            _mm256_set1_ps(if self.image.periodic[k] {
                self.image.len[k] as f32
            } else {
                0.0
            })
        });
        let half = [0, 1, 2].map(|k| _mm256_set1_ps(self.image.half[k] as f32));
        let neg_half = [0, 1, 2].map(|k| _mm256_set1_ps(-self.image.half[k] as f32));
        let (rif, wid) = (_mm256_set1_ps(ri as f32), _mm256_set1_ps(widen as f32));
        let columns = [&cols.x, &cols.y, &cols.z];
        let mut n = 0;
        for &(lo, hi) in runs {
            let mut q = lo;
            while q < hi {
                let mut d = [_mm256_setzero_ps(); 3];
                for k in 0..3 {
                    // SAFETY: q < hi, and the columns have eight spare entries.
                    let x = _mm256_loadu_ps(columns[k].as_ptr().add(q));
                    let mut dk = _mm256_sub_ps(p[k], x);
                    if FOLD {
                        let down = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(dk, half[k]), len[k]);
                        let up =
                            _mm256_and_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(dk, neg_half[k]), len[k]);
                        dk = _mm256_add_ps(_mm256_sub_ps(dk, down), up);
                    }
                    d[k] = dk;
                }
                let d2 = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(d[0], d[0]), _mm256_mul_ps(d[1], d[1])),
                    _mm256_mul_ps(d[2], d[2]),
                );
                let c2 = if MONO {
                    c2m
                } else {
                    let c = _mm256_mul_ps(
                        _mm256_add_ps(rif, _mm256_loadu_ps(cols.r.as_ptr().add(q))),
                        wid,
                    );
                    _mm256_mul_ps(c, c)
                };
                let m = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(d2, c2)) as usize;
                let off = me.wrapping_sub(q);
                let m = m & !(((off < 8) as usize) << (off & 7));
                let m = m & (0xff >> (8 - (hi - q).min(8)));
                let (low, high) = (m & 0xf, m >> 4);
                let at = hits.as_mut_ptr();
                // SAFETY: `hits` has room for eight past any count.
                _mm_storeu_si128(
                    at.add(n) as *mut __m128i,
                    _mm_add_epi32(_mm_set1_epi32(q as i32), COMPACT[low]),
                );
                n += low.count_ones() as usize;
                _mm_storeu_si128(
                    at.add(n) as *mut __m128i,
                    _mm_add_epi32(_mm_set1_epi32(q as i32 + 4), COMPACT[high]),
                );
                n += high.count_ones() as usize;
                q += 8;
            }
        }
        n
    }

    /// The force on held particle `i` of cell `c` when some neighbour sits
    /// exactly on its centre: such a pair pushes along a direction drawn
    /// from the two ids. Sums in (cell, id) order.
    pub(super) fn slow(
        &self,
        plan: &Plan,
        particles: &Particles,
        pos: &[[f64; 3]],
        c: usize,
        i: usize,
        seed: u64,
    ) -> [f64; 3] {
        let near = plan.neighbour_cells(c);
        let others = near
            .as_slice()
            .iter()
            .flat_map(|&nc| particles.cell(nc as usize))
            .filter(|&j| j != i)
            .map(|j| (pos[j], particles.r(j), particles.id[j]));
        self.tie_sum(pos[i], particles.r(i), particles.id[i], others, seed)
    }

    /// The force on the sphere at `pi` (unscaled radius `r`, id `idi`) from
    /// `others` (centre, unscaled radius, id; itself left out), in their
    /// order, coincident centres pushed along a direction drawn from the
    /// two ids.
    pub(super) fn tie_sum(
        &self,
        pi: [f64; 3],
        r: f64,
        idi: u64,
        others: impl Iterator<Item = ([f64; 3], f64, u64)>,
        seed: u64,
    ) -> [f64; 3] {
        let ri = r * self.scale;
        let inv_r_min = self.inv_r_min();
        let mut acc = [0.0; 3];
        for (pj, rj, idj) in others {
            let rj = rj * self.scale;
            let contact = (ri + rj) * self.inflate;
            let d = self.image.delta(&pj, &pi);
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 >= contact * contact {
                continue;
            }
            let (s, u) = if d2 > 0.0 {
                let dist = d2.sqrt();
                (contact / dist - 1.0, d)
            } else {
                let u = tie_direction(seed, idi.min(idj), idi.max(idj));
                (if idi < idj { contact } else { -contact }, u)
            };
            let s = s * weight(ri.min(rj), inv_r_min);
            acc[0] += s * u[0];
            acc[1] += s * u[1];
            acc[2] += s * u[2];
        }
        acc
    }

    /// The pair force `acc` of a sphere of (requested) radius `r` at `p`
    /// with its weight added, when a bed settles (`r^3` times the smallest
    /// sphere's), and the walls' reaction: the part pushing a sphere that
    /// touches a wall into it is taken away (the step holds it there, see
    /// `fire`), so a bed at rest has no net force.
    #[inline(always)]
    pub(super) fn with_weight(&self, mut acc: [f64; 3], r: f64, p: &[f64; 3]) -> [f64; 3] {
        if let Some((axis, g)) = self.gravity {
            let s = r / self.r_min;
            acc[axis] -= g * (s * s * s);
            for a in 0..3 {
                if self.image.periodic[a] {
                    continue;
                }
                let lo = self.origin[a];
                let (lo_a, hi_a) = (lo + r * self.scale, lo + self.image.len[a] - r * self.scale);
                if (p[a] <= lo_a && acc[a] < 0.0) || (p[a] >= hi_a && acc[a] > 0.0) {
                    acc[a] = 0.0;
                }
            }
        }
        acc
    }

    /// `1 / (r_min scale)`: the grown smallest radius, inverted (see
    /// [`weight`]).
    #[inline(always)]
    fn inv_r_min(&self) -> f64 {
        1.0 / (self.r_min * self.scale)
    }
}
