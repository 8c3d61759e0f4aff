//! The run scans in AVX-512, where the CPU has it (found at run time: the
//! build's baseline is AVX2): [`super::scan_run_portable`] sixteen rows at
//! a time, every run of a search in one call. The same integer separations
//! and the same f64 products and sums in the same order (no fused
//! multiply-add), so the same bits; a run's last rows are loaded under a
//! mask instead of padded, and the rows within the limit are compressed in
//! a register and stored whole.

use super::{Limit, Segment};
use std::arch::x86_64::*;

/// Rows tested together.
pub(super) const LANES: usize = 16;

/// True when this CPU runs [`scan_segments`].
pub(super) fn available() -> bool {
    is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx512bw")
        && is_x86_feature_detected!("avx512vl")
}

/// Scans `segments` in order (`D` their axis; `offset` the store's
/// offsets), writing the rows within the limit and their slots to the
/// fronts of `rows` and `slots`; returns how many.
///
/// # Safety
/// The CPU must have what [`available`] checks.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
pub(super) unsafe fn scan_segments<const D: usize>(
    offset: [&[u16]; 3],
    segments: &[Segment],
    limit: Limit,
    rows: &mut [u32],
    slots: &mut [u32],
) -> usize {
    let held: usize = segments.iter().map(|s| s.rows.len()).sum();
    assert!(rows.len() >= held + LANES && slots.len() >= held + LANES);
    let lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let step = limit.step.map(|s| _mm512_set1_pd(s));
    let lim2 = _mm512_set1_pd(limit.lim2);
    let one = _mm512_set1_epi32(1);
    let mut found = 0;
    for segment in segments {
        let (first, end) = (segment.rows.start as usize, segment.rows.end as usize);
        assert!(offset.iter().all(|o| end <= o.len()));
        let frame = &segment.frame;
        // Lane k of the block q rows in is past boundary b when
        // q + k > b - first - 1 (a boundary before the run: every lane).
        let before = frame
            .bounds
            .map(|b| _mm512_set1_epi32((b as i64 - first as i64).max(0) as i32 - 1));
        let rise = frame.rise.map(|r| _mm512_set1_epi32(r));
        let image = frame.image.map(|i| _mm512_set1_epi32(i));
        // Rows are u32: their lanes wrap as u32 does.
        let first_row = _mm512_set1_epi32(first as u32 as i32);
        let first_slot = _mm512_set1_epi32(frame.slot as i32);
        let p = offset.map(|o| o.as_ptr().add(first));
        let len = end - first;
        let mut q = 0;
        while q < len {
            let valid: __mmask16 = if len - q >= LANES {
                0xffff
            } else {
                ((1u32 << (len - q)) - 1) as u16
            };
            let rel = _mm512_add_epi32(_mm512_set1_epi32(q as i32), lane);
            let m0 = _mm512_cmpgt_epi32_mask(rel, before[0]);
            let m1 = _mm512_cmpgt_epi32_mask(rel, before[1]);
            let axis = |axis: usize| {
                let o = _mm256_maskz_loadu_epi16(valid, p[axis].add(q) as *const i16);
                let mut s = _mm512_add_epi32(_mm512_cvtepu16_epi32(o), image[axis]);
                if axis == D {
                    s = _mm512_mask_add_epi32(s, m0, s, rise[0]);
                    s = _mm512_mask_add_epi32(s, m1, s, rise[1]);
                }
                let lo = _mm512_cvtepi32_pd(_mm512_castsi512_si256(s));
                let hi = _mm512_cvtepi32_pd(_mm512_extracti64x4_epi64::<1>(s));
                (_mm512_mul_pd(lo, step[axis]), _mm512_mul_pd(hi, step[axis]))
            };
            let (x, y, z) = (axis(0), axis(1), axis(2));
            let within = |x: __m512d, y: __m512d, z: __m512d| {
                let d2 = _mm512_add_pd(
                    _mm512_add_pd(_mm512_mul_pd(x, x), _mm512_mul_pd(y, y)),
                    _mm512_mul_pd(z, z),
                );
                _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d2, lim2) as u16
            };
            let mask = (within(x.0, y.0, z.0) | within(x.1, y.1, z.1) << 8) & valid;
            let row = _mm512_add_epi32(first_row, rel);
            let slot = _mm512_mask_add_epi32(first_slot, m0, first_slot, one);
            let slot = _mm512_mask_add_epi32(slot, m1, slot, one);
            _mm512_storeu_si512(
                rows.as_mut_ptr().add(found) as *mut __m512i,
                _mm512_maskz_compress_epi32(mask, row),
            );
            _mm512_storeu_si512(
                slots.as_mut_ptr().add(found) as *mut __m512i,
                _mm512_maskz_compress_epi32(mask, slot),
            );
            found += mask.count_ones() as usize;
            q += LANES;
        }
    }
    found
}
