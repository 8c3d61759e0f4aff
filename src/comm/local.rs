//! The single-process [`Comm`]: every reduction is the identity and no
//! message is ever sent.

use super::{Comm, NeighbourMessages};

/// One process, no messages.
#[derive(Debug, Default, Clone, Copy)]
pub struct Local;

impl Comm for Local {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn sum_u64(&self, value: u64) -> u64 {
        value
    }
    fn sum_u128(&self, value: u128) -> u128 {
        value
    }
    fn max_f64(&self, value: f64) -> f64 {
        value
    }
    fn max_u64(&self, value: u64) -> u64 {
        value
    }
    fn exclusive_scan_u64(&self, _value: u64) -> u64 {
        0
    }
    fn all_gather_u64(&self, value: u64) -> Vec<u64> {
        vec![value]
    }
    fn exchange_with_neighbours(
        &self,
        lower: Option<usize>,
        upper: Option<usize>,
        _outgoing: NeighbourMessages,
    ) -> NeighbourMessages {
        // A lone rank holds every plane, so the plan gives it no neighbours.
        assert!(
            lower.is_none() && upper.is_none(),
            "a single process has no neighbours"
        );
        NeighbourMessages::default()
    }
}
