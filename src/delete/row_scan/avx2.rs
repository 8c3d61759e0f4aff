//! The AVX2 kernels: [`super::within_portable`] and
//! [`super::compact_portable`] eight lanes at a time, with the same
//! integer separations and the same f64 products and sums in the same
//! order (no fused multiply-add), so the same bits.

use super::{Limit, RunFrame, BLOCK};
use std::arch::x86_64::*;

/// For each 8-bit mask, its set lanes in order (then zeros).
const COMPACT: [[u32; BLOCK]; 256] = {
    let mut t = [[0u32; BLOCK]; 256];
    let mut m = 0;
    while m < 256 {
        let (mut k, mut lane) = (0, 0);
        while lane < BLOCK {
            if m & (1 << lane) != 0 {
                t[m][k] = lane as u32;
                k += 1;
            }
            lane += 1;
        }
        m += 1;
    }
    t
};

/// What every block of one run shares, in registers.
struct Run {
    /// Lane k: k.
    lane: __m256i,
    /// The run's first row.
    first: __m256i,
    /// The run's boundaries less one, from its first row.
    before: [__m256i; 2],
    rise: [__m256i; 2],
    image: [__m256i; 3],
    step: [__m256d; 3],
    lim2: __m256d,
    slot: __m256i,
}

impl Run {
    #[inline(always)]
    unsafe fn new(first: usize, frame: &RunFrame, limit: Limit) -> Self {
        // A boundary before the run's first row counts from -1 (every
        // lane is past it), one after a block's reach never applies.
        let before = frame
            .bounds
            .map(|b| _mm256_set1_epi32((b as i64 - first as i64).max(0) as i32 - 1));
        Run {
            lane: _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            first: _mm256_set1_epi32(first as i32),
            before,
            rise: frame.rise.map(|r| _mm256_set1_epi32(r)),
            image: frame.image.map(|i| _mm256_set1_epi32(i)),
            step: limit.step.map(|s| _mm256_set1_pd(s)),
            lim2: _mm256_set1_pd(limit.lim2),
            slot: _mm256_set1_epi32(frame.slot as i32),
        }
    }

    /// The block of eight rows at `o` (its first row `q` rows into the
    /// run): writes the rows within the limit that `keep` admits and
    /// their slots to `rows` and `slots`, returns how many.
    #[inline(always)]
    unsafe fn block<const D: usize>(
        &self,
        o: [*const u16; 3],
        q: usize,
        keep: u32,
        rows: *mut u32,
        slots: *mut u32,
    ) -> usize {
        let rel = _mm256_add_epi32(_mm256_set1_epi32(q as i32), self.lane);
        let m0 = _mm256_cmpgt_epi32(rel, self.before[0]);
        let m1 = _mm256_cmpgt_epi32(rel, self.before[1]);
        let rise = _mm256_add_epi32(
            _mm256_and_si256(m0, self.rise[0]),
            _mm256_and_si256(m1, self.rise[1]),
        );
        let axis = |axis: usize| {
            let o = _mm256_cvtepu16_epi32(_mm_loadu_si128(o[axis] as *const __m128i));
            let mut q = _mm256_add_epi32(o, self.image[axis]);
            if axis == D {
                q = _mm256_add_epi32(q, rise);
            }
            let s = self.step[axis];
            (
                _mm256_mul_pd(_mm256_cvtepi32_pd(_mm256_castsi256_si128(q)), s),
                _mm256_mul_pd(_mm256_cvtepi32_pd(_mm256_extracti128_si256::<1>(q)), s),
            )
        };
        let (x, y, z) = (axis(0), axis(1), axis(2));
        let half = |x: __m256d, y: __m256d, z: __m256d| {
            let d2 = _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(x, x), _mm256_mul_pd(y, y)),
                _mm256_mul_pd(z, z),
            );
            _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d2, self.lim2)) as u32
        };
        let mask = (half(x.0, y.0, z.0) | half(x.1, y.1, z.1) << 4) & keep;
        let order = _mm256_loadu_si256(COMPACT[mask as usize].as_ptr() as *const __m256i);
        let row = _mm256_add_epi32(self.first, rel);
        let slot = _mm256_sub_epi32(_mm256_sub_epi32(self.slot, m0), m1);
        _mm256_storeu_si256(
            rows as *mut __m256i,
            _mm256_permutevar8x32_epi32(row, order),
        );
        _mm256_storeu_si256(
            slots as *mut __m256i,
            _mm256_permutevar8x32_epi32(slot, order),
        );
        mask.count_ones() as usize
    }
}

/// [`super::scan_run_portable`], loading the offsets in place: the
/// last block of a run of at least a block ends with the run (its lanes
/// already tested masked off).
#[inline(always)]
pub(super) unsafe fn scan_run<const D: usize>(
    o: [&[u16]; 3],
    first: usize,
    frame: &RunFrame,
    limit: Limit,
    out: (&mut [u32], &mut [u32]),
) -> usize {
    let len = o[0].len();
    assert!(o[1].len() == len && o[2].len() == len);
    assert!(out.0.len() >= len + BLOCK && out.1.len() >= len + BLOCK);
    let (rows, slots) = (out.0.as_mut_ptr(), out.1.as_mut_ptr());
    let run = Run::new(first, frame, limit);
    let mut found = 0;
    let mut q = 0;
    while q + BLOCK <= len {
        let p = o.map(|o| o.as_ptr().add(q));
        found += run.block::<D>(p, q, 0xff, rows.add(found), slots.add(found));
        q += BLOCK;
    }
    if q < len {
        if len >= BLOCK {
            let back = len - BLOCK;
            let p = o.map(|o| o.as_ptr().add(back));
            let keep = (0xff << (q - back)) & 0xff;
            found += run.block::<D>(p, back, keep, rows.add(found), slots.add(found));
        } else {
            let mut pad = [[0u16; BLOCK]; 3];
            for (pad, o) in pad.iter_mut().zip(o) {
                pad[..len].copy_from_slice(o);
            }
            let p = [pad[0].as_ptr(), pad[1].as_ptr(), pad[2].as_ptr()];
            let keep = (1 << len) - 1;
            found += run.block::<D>(p, 0, keep, rows.add(found), slots.add(found));
        }
    }
    found
}
