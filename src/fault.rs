//! Injected faults, for the tests of failing ranks: with
//! `PACKGEN_FAIL_AT=RANK:STAGE` in the environment, rank RANK (`*`: every
//! rank) fails when stage STAGE (`insert`, `delete`, `refill`, `to_target`,
//! `relax`, `measure and write`) starts. Without the variable nothing
//! happens.

use crate::comm::Comm;
use crate::error::{Error, Result};

/// The environment variable that injects a fault.
pub const VARIABLE: &str = "PACKGEN_FAIL_AT";

/// Fails on this rank if `PACKGEN_FAIL_AT` names it and `stage`.
pub fn at_stage(comm: &dyn Comm, stage: &str) -> Result<()> {
    match std::env::var(VARIABLE) {
        Ok(spec) if matches(&spec, comm.rank(), stage) => Err(Error::Injected {
            rank: comm.rank(),
            stage: stage.to_string(),
        }),
        _ => Ok(()),
    }
}

fn matches(spec: &str, rank: usize, stage: &str) -> bool {
    spec.split_once(':').is_some_and(|(r, s)| {
        (r.trim() == "*" || r.trim().parse() == Ok(rank)) && s.trim() == stage
    })
}

#[cfg(test)]
mod tests {
    use super::matches;

    #[test]
    fn a_spec_names_one_rank_and_one_stage() {
        assert!(matches("1:delete", 1, "delete"));
        assert!(matches(" 0 : measure and write", 0, "measure and write"));
        assert!(!matches("1:delete", 0, "delete"));
        assert!(!matches("1:delete", 1, "insert"));
        assert!(!matches("delete", 1, "delete"));
        assert!(!matches("x:delete", 1, "delete"));
        assert!(matches("*:insert", 0, "insert") && matches("*:insert", 3, "insert"));
        assert!(!matches("*:insert", 3, "delete"));
    }
}
