//! What the gathered kernel's scans do with the bit masks of their
//! blocks: visit the hits in order until one stops them, or count them.

use super::BLOCK;

/// What a scan does with the masks of its blocks.
pub(super) trait Hits {
    type Out;
    /// The entries of the first `n` (padded to blocks) whose bit is set in
    /// `mask(block start)`, but `e`.
    fn take(self, n: usize, e: usize, mask: impl Fn(usize) -> u32) -> Self::Out;
}

/// Visits the hits in order with the closure until it returns true
/// (whether it did).
pub(super) struct Visit<F>(pub(super) F);

impl<F: FnMut(usize) -> bool> Hits for Visit<F> {
    type Out = bool;
    #[inline(always)]
    fn take(self, n: usize, e: usize, mask: impl Fn(usize) -> u32) -> bool {
        visit_hits(n, e, mask, self.0)
    }
}

/// Counts the hits (padding entries lie beyond any reach).
pub(super) struct Count;

impl Hits for Count {
    type Out = usize;
    #[inline(always)]
    fn take(self, n: usize, e: usize, mask: impl Fn(usize) -> u32) -> usize {
        let mut count = 0;
        for base in (0..n.div_ceil(BLOCK) * BLOCK).step_by(BLOCK) {
            let mut mask = mask(base);
            if (base..base + BLOCK).contains(&e) {
                mask &= !(1 << (e - base));
            }
            count += mask.count_ones() as usize;
        }
        count
    }
}

/// Calls `hit(j)` for the entries `j` of the first `n` (padded to blocks)
/// whose bit is set in `mask(block start)`, but `e`, in order, until it
/// returns true; returns whether it did.
#[inline(always)]
fn visit_hits(
    n: usize,
    e: usize,
    mask: impl Fn(usize) -> u32,
    mut hit: impl FnMut(usize) -> bool,
) -> bool {
    let padded = n.div_ceil(BLOCK) * BLOCK;
    for base in (0..padded).step_by(BLOCK) {
        let mut mask = mask(base);
        if (base..base + BLOCK).contains(&e) {
            mask &= !(1 << (e - base));
        }
        while mask != 0 {
            let k = mask.trailing_zeros() as usize;
            if hit(base + k) {
                return true;
            }
            mask &= mask - 1;
        }
    }
    false
}
