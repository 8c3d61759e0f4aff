//! The gathered kernel's test of one limit for every entry: eight entries
//! at a time, in two AVX2 halves (the build's baseline) or in one AVX-512
//! vector where the CPU has it (found at run time). Both do the portable
//! test's f64 operations in its order, `((p - centre) * step)^2` summed
//! x, y, z and compared with the limit, with no fused multiply-add: the
//! same bits.

use super::hits::Hits;
use std::arch::x86_64::*;

/// A bit per entry of the eight at `p` (x, y, z) whose squared distance
/// from `centre`, `((p - centre) * step)^2` summed x, y, z, is below
/// `lim2`.
///
/// # Safety
/// Eight f64 must be readable at each of `p`.
#[inline(always)]
pub(super) unsafe fn within_avx2(
    p: [*const f64; 3],
    centre: [f64; 3],
    step: [f64; 3],
    lim2: f64,
) -> u32 {
    let half = |k: usize| {
        let d: [__m256d; 3] = std::array::from_fn(|axis| {
            let v = _mm256_loadu_pd(p[axis].add(4 * k));
            _mm256_mul_pd(
                _mm256_sub_pd(v, _mm256_set1_pd(centre[axis])),
                _mm256_set1_pd(step[axis]),
            )
        });
        let d2 = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])),
            _mm256_mul_pd(d[2], d[2]),
        );
        _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d2, _mm256_set1_pd(lim2))) as u32
    };
    half(0) | half(1) << 4
}

/// Hands `hits` the masks of the first `n` entries of `p` (x, y, z;
/// padded to blocks of eight) within `lim2` of entry `e` at `centre`, a
/// block to a vector.
///
/// # Safety
/// The CPU must have AVX-512F, and each of `p` must hold `n` rounded up
/// to a multiple of eight.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn scan_avx512<H: Hits>(
    p: [&[f64]; 3],
    n: usize,
    e: usize,
    centre: [f64; 3],
    step: [f64; 3],
    lim2: f64,
    hits: H,
) -> H::Out {
    let centre = centre.map(|c| _mm512_set1_pd(c));
    let step = step.map(|s| _mm512_set1_pd(s));
    let lim2 = _mm512_set1_pd(lim2);
    let mask = |base: usize| {
        let d: [__m512d; 3] = std::array::from_fn(|axis| {
            // SAFETY: `base + 8` is within the padded entries.
            let v = unsafe { _mm512_loadu_pd(p[axis].as_ptr().add(base)) };
            _mm512_mul_pd(_mm512_sub_pd(v, centre[axis]), step[axis])
        });
        let d2 = _mm512_add_pd(
            _mm512_add_pd(_mm512_mul_pd(d[0], d[0]), _mm512_mul_pd(d[1], d[1])),
            _mm512_mul_pd(d[2], d[2]),
        );
        _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d2, lim2) as u32
    };
    hits.take(n, e, mask)
}
