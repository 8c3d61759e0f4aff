//! The pair law's AVX2 kernels: the single-precision prefilter, eight
//! candidates at a time, and the pair sum, four at a time (the same
//! operations as the portable code, lane by lane, and the same exact
//! fixed-point sum, so the same bits).

use super::*;

/// For each 4-bit lane mask, the set lanes in order (then zeros): the
/// compaction table of [`PairLaw::hits_f32`].
const COMPACT: [std::arch::x86_64::__m128i; 16] = {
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

impl PairLaw {
    /// The candidates of `runs` (but `me`) that may lie within the inflated
    /// contact of the particle at `pi` (radius `ri`), eight at a time in
    /// single precision with a slack: every candidate the exact test keeps,
    /// in order, and perhaps a few just beyond (their force is zero). Same
    /// result on every rank and thread count (it depends on the data only).
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(in crate::relax::forces) unsafe fn hits_f32<const MONO: bool, const FOLD: bool>(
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

    /// [`PairLaw::sum`] with the separations, distances and pair factors of
    /// four candidates at a time in AVX2 (the same operations on each, so
    /// the same bits), and the force summed candidate by candidate in
    /// order.
    ///
    /// # Safety
    /// The CPU has AVX2. The function has no `target_feature` of its own so
    /// that it can be `inline(always)` into the AVX2 force kernel: called
    /// once per sphere, its arguments and results went through the stack,
    /// and the loads of the centre and the force stalled on store
    /// forwarding (README, "The pair sum inlined").
    #[inline(always)]
    pub(in crate::relax::forces) unsafe fn sum_avx2<const MONO: bool, const FOLD: bool>(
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
        // A lane beyond the inflated contact, or beyond the group, adds a
        // pair term of `+0` or `-0`; adding either to a sum that started
        // at `+0` changes no bit, so every group adds its four lanes.
        // Beyond the inflated contact a lane is beyond the real contact
        // after rounding too (`sqrt(d2) > sum`): it neither counts as
        // overlapping nor raises `worst` above 0, so a group without a
        // pushing lane changes no bit and may be skipped.
        // One radius skips none: mid-descent whether a group pushes is a
        // coin toss, and the mispredictions cost more (4-5 % of a 10^6
        // relaxation) than the skipped groups save. Among sizes most
        // candidates of a large sphere are far (the skip saves 2-4 % on
        // the lognormal box of 6).
        let skip_far = !MONO && self.inflate >= 1.0 + 1e-9;
        let (fixed, inv_fixed) = if MONO {
            (0.0, 0.0) // one radius sums its floats in order
        } else {
            self.fixed_scale(ri)
        };
        let (fixed_v, magic_v) = (_mm256_set1_pd(fixed), _mm256_set1_pd(MAGIC));
        let mut acc_v = [_mm256_setzero_si256(); 3];
        // Sizes: the lanes added (each with `MAGIC`'s bits). One radius:
        // the force as (x, y, z, 0), its terms added in order.
        let mut terms = 0u64;
        let mut ordered_v = zero_v;
        // The other figures stay in vectors (sizes: the force's fixed-point
        // units, an exact sum; a minimum, a maximum, a count and an any),
        // the same values whatever the lane order.
        let mut nearest_v = _mm256_set1_pd(f64::INFINITY);
        let mut worst_v = zero_v;
        let mut ends = 0u64;
        let mut zero = false;
        for group in hits.chunks(4) {
            let m = group.len();
            // A partial group repeats its last candidate in the empty
            // lanes: the same four loads as a full group, no branch per
            // lane, and `VALID` masks those lanes to exact zeros below.
            let last = group[m - 1];
            let at = |l: usize| if l < m { group[l] } else { last };
            let padded = [at(0), at(1), at(2), at(3)];
            // SAFETY: the CPU has AVX2 (the caller's promise); the centres
            // are indexed with bounds checks.
            let (cols, rj) = Self::four_centres::<MONO>(exact, &padded, self.scale);
            let mut d = [zero_v; 3];
            for k in 0..3 {
                let mut dk = _mm256_sub_pd(p[k], cols[k]);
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
            let inside = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(d2, _mm256_mul_pd(contact, contact)),
                valid,
            );
            if skip_far && _mm256_movemask_pd(inside) == 0 {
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
            // A lane beyond the contact or the group adds an exact zero.
            if MONO {
                // Lane l's term as (x, y, z, 0), added to the force in
                // lane order: each axis adds the same terms in the same
                // order as one scalar sum per axis, in one register.
                let [fx, fy, fz] = [0, 1, 2].map(|k| _mm256_mul_pd(s, d[k]));
                let xy02 = _mm256_unpacklo_pd(fx, fy); // x0 y0 x2 y2
                let xy13 = _mm256_unpackhi_pd(fx, fy); // x1 y1 x3 y3
                let z02 = _mm256_unpacklo_pd(fz, zero_v); // z0 0 z2 0
                let z13 = _mm256_unpackhi_pd(fz, zero_v); // z1 0 z3 0
                ordered_v = _mm256_add_pd(ordered_v, _mm256_permute2f128_pd::<0x20>(xy02, z02));
                ordered_v = _mm256_add_pd(ordered_v, _mm256_permute2f128_pd::<0x20>(xy13, z13));
                ordered_v = _mm256_add_pd(ordered_v, _mm256_permute2f128_pd::<0x31>(xy02, z02));
                ordered_v = _mm256_add_pd(ordered_v, _mm256_permute2f128_pd::<0x31>(xy13, z13));
            } else {
                // Each lane's fixed-point units (an exact zero: `MAGIC`'s
                // bits).
                for k in 0..3 {
                    let f = _mm256_mul_pd(_mm256_mul_pd(s, d[k]), fixed_v);
                    let f = _mm256_add_pd(f, magic_v);
                    acc_v[k] = _mm256_add_epi64(acc_v[k], _mm256_castpd_si256(f));
                }
                terms += 4;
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
        let acc = if MONO {
            let t = lanes(ordered_v);
            [t[0], t[1], t[2]]
        } else {
            acc_v.map(|v| {
                let mut t = [0u64; 4];
                _mm256_storeu_si256(t.as_mut_ptr() as *mut __m256i, v);
                let sum = t.iter().fold(0u64, |a, &x| a.wrapping_add(x));
                unfixed(sum, terms, inv_fixed)
            })
        };
        let nearest = lanes(nearest_v).into_iter().fold(f64::INFINITY, f64::min);
        let mut worst = lanes(worst_v).into_iter().fold(0.0f64, f64::max);
        if MONO && nearest < 2.0 * ri {
            worst = (2.0 * ri - nearest) / ri;
        }
        (acc, worst, ends, zero)
    }

    /// The centres (as x, y and z vectors) and scaled radii of the four
    /// candidates `group`, each centre read as one pair and one single
    /// and transposed in registers: the lanes hold the values a copy
    /// through memory would, without its stalled store forwarding (the
    /// 10^6 periodic relaxation: 10.5-11.0 s against 11.2 s, the same
    /// bits).
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn four_centres<const MONO: bool>(
        exact: Exact,
        group: &[u32],
        scale: f64,
    ) -> ([std::arch::x86_64::__m256d; 3], std::arch::x86_64::__m256d) {
        use std::arch::x86_64::*;
        let at = |l: usize| exact.pos[group[l] as usize].as_ptr();
        let (p0, p1, p2, p3) = (at(0), at(1), at(2), at(3));
        // (x0, y0, x2, y2) and (x1, y1, x3, y3).
        let a02 =
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(p0)), _mm_loadu_pd(p2));
        let a13 =
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(p1)), _mm_loadu_pd(p3));
        let x = _mm256_unpacklo_pd(a02, a13);
        let y = _mm256_unpackhi_pd(a02, a13);
        let z01 = _mm_loadh_pd(_mm_load_sd(p0.add(2)), p1.add(2));
        let z23 = _mm_loadh_pd(_mm_load_sd(p2.add(2)), p3.add(2));
        let z = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(z01), z23);
        let r = if MONO {
            _mm256_setzero_pd()
        } else {
            let r = |l: usize| exact.r[group[l] as usize] * scale;
            _mm256_set_pd(r(3), r(2), r(1), r(0))
        };
        ([x, y, z], r)
    }
}
