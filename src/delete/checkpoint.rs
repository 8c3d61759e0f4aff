//! Checkpoints of a deletion (algorithms 1, 2 and priority), and the
//! states a resumed one starts from.
//!
//! A deletion is checkpointed between its rounds: algorithm 1's bands of
//! the priority order, algorithm 2's thresholds, priority's rounds. What a
//! round leaves is the candidates' states alone: which are decided and
//! which deleted. Everything else is recomputed from them: the candidates
//! are a pure function of (scene, seed, cell, index) and are drawn again;
//! algorithm 1's band labels come from the ids; algorithm 2's overlap
//! counts are the numbers of conflicting candidates still present (the
//! counts it keeps by decrements, so counted afresh they are the same);
//! priority's degrees are counted afresh every round anyway. So a
//! checkpoint holds one state byte per candidate, in canonical order (cell,
//! then index in the cell: the order on any rank count), with the
//! candidates of each cell plane, and a few named values: the rounds done,
//! where the next one starts, and the counts a summary needs. The file
//! format and the collective, atomic write are `crate::write`'s.

use super::state;
use crate::candidates::Candidates;
use crate::checkpoint::{check_record, Checkpointing};
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::particles::CellRows;
use crate::plan::Plan;
use crate::trace::{RunTrace, StageTrace};
use crate::write::{self, CheckpointBody, CheckpointRecord, StateRows};
use std::path::Path;

/// The bits of a state a checkpoint keeps (the rest are a round's
/// scratch, clear between rounds, or algorithm 1's band labels).
const KEPT_BITS: u8 = state::DELETED | state::DECIDED;

/// Where a deletion stands after a round (identical on every rank).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct At {
    /// Rounds done: algorithm 1's bands, algorithm 2's thresholds, or
    /// priority's rounds.
    pub rounds: u64,
    /// Where the next round starts: algorithm 1's next band, algorithm 2's
    /// next threshold, or priority's rounds done.
    pub next: u64,
    /// Algorithm 1's halo exchange rounds so far (0 for the others).
    pub exchanges: u64,
    /// Candidates inserted, over all ranks.
    pub candidates: u64,
    /// True when the scene named no algorithm, so that a deletion short of
    /// its target goes on to relaxation (the recorded scene names one).
    pub may_relax: bool,
}

/// The names of the state values, in the order of [`encode`].
const KEYS: [&str; 5] = [
    "deletion_rounds",
    "deletion_next",
    "deletion_exchanges",
    "candidates",
    "may_relax",
];

fn encode(at: &At) -> Vec<(String, u64)> {
    let values = [
        at.rounds,
        at.next,
        at.exchanges,
        at.candidates,
        at.may_relax as u64,
    ];
    KEYS.iter().map(|k| k.to_string()).zip(values).collect()
}

fn decode(v: &[u64]) -> At {
    At {
        rounds: v[0],
        next: v[1],
        exchanges: v[2],
        candidates: v[3],
        may_relax: v[4] != 0,
    }
}

/// Writes the checkpoint of the deletion of `store` at `at`, whose states
/// are `states` and whose trace so far is `delete`. Collective.
pub fn write(
    plan: &Plan,
    store: &Candidates,
    comm: &dyn Comm,
    states: &[u8],
    c: &Checkpointing,
    delete: StageTrace,
    at: &At,
) -> Result<()> {
    let plane_counts = plane_counts(plan, store);
    let rows = StateRows {
        state: &states[store.owned(plan)],
        mask: KEPT_BITS,
        plane_counts: &plane_counts,
        first_plane: plan.first_plane,
        planes: plan.grid.planes(),
    };
    let mut trace = c.prior.clone();
    trace.stages.push(delete);
    let record = CheckpointRecord {
        scene: c.scene.clone(),
        packgen_version: env!("CARGO_PKG_VERSION").to_string(),
        state: encode(at),
        trace,
    };
    let body = CheckpointBody::Candidates(rows);
    write::write_checkpoint(&c.path, comm, &body, &record, &c.hints)
}

/// Candidates of each of this rank's planes.
fn plane_counts(plan: &Plan, store: &Candidates) -> Vec<u64> {
    let pc = plan.grid.plane_cells();
    let first = plan.owned_cells().start;
    (0..plan.owned_planes())
        .map(|k| store.cells(first + k * pc..first + (k + 1) * pc).len() as u64)
        .collect()
}

/// A deletion read back from its checkpoint.
#[derive(Debug)]
pub struct Resumed {
    pub at: At,
    /// The stages before the deletion (insert).
    pub prior: RunTrace,
    /// The deletion's trace up to the checkpoint.
    pub delete: StageTrace,
}

/// Reads the checkpoint at `path` into the owned rows of `states` (the
/// halo rows are the caller's to refresh), after checking that it was
/// written by this version for `scene` (the resolved scene's TOML) and
/// that it holds the candidates `store` drew again. Every rank gets the
/// same `Ok` or `Err`. Collective.
pub fn read(
    plan: &Plan,
    store: &Candidates,
    comm: &dyn Comm,
    path: &Path,
    scene: &str,
    states: &mut [u8],
) -> Result<Resumed> {
    let local = read_local(plan, store, path, scene, states);
    if comm.any(local.is_err()) {
        return Err(local.err().unwrap_or_else(|| Error::Input {
            path: path.to_path_buf(),
            message: "not a usable packgen checkpoint (on another rank)".into(),
        }));
    }
    let resumed = local?;
    let held = comm.sum_u64(store.owned(plan).len() as u64);
    if held != resumed.at.candidates {
        return Err(unusable(
            path,
            format!(
                "it was written for {} candidates, this scene draws {held}",
                resumed.at.candidates
            ),
        ));
    }
    Ok(resumed)
}

fn unusable(path: &Path, message: String) -> Error {
    Error::Input {
        path: path.to_path_buf(),
        message: format!("not a usable packgen checkpoint: {message}"),
    }
}

fn read_local(
    plan: &Plan,
    store: &Candidates,
    path: &Path,
    scene: &str,
    states: &mut [u8],
) -> Result<Resumed> {
    let planes = plan.first_plane..plan.end_plane;
    let (record, read, counts) =
        write::read_candidate_states(path, &KEYS, planes, plan.grid.planes())?;
    check_record(&record, scene, path)?;
    let values: Vec<u64> = record.state.iter().map(|(_, v)| *v).collect();
    let at = decode(&values);
    let mut prior = record.trace;
    let delete = match prior.stages.pop() {
        Some(s) if s.name == "delete" => s,
        _ => return Err(unusable(path, "no delete trace".into())),
    };
    if counts != plane_counts(plan, store) {
        return Err(unusable(
            path,
            "its candidates per cell plane are not this scene's".into(),
        ));
    }
    if read.iter().any(|&s| s & !KEPT_BITS != 0) {
        return Err(unusable(path, "a candidate state is out of range".into()));
    }
    states[store.owned(plan)].copy_from_slice(&read);
    Ok(Resumed { at, prior, delete })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn where_a_deletion_stands_round_trips() {
        for may_relax in [false, true] {
            let at = At {
                rounds: 7,
                next: u64::MAX - 3,
                exchanges: 41,
                candidates: 1 << 40,
                may_relax,
            };
            let encoded = encode(&at);
            assert_eq!(encoded.len(), KEYS.len());
            let values: Vec<u64> = encoded.iter().map(|(_, v)| *v).collect();
            assert_eq!(decode(&values), at);
        }
    }
}
