//! The record of a run: per-stage rows of error against run time, and the
//! wall time of every stage. Stages append; `write` stores it under
//! `/diagnostics`; the summary prints it.

use std::time::Instant;

/// One row of a stage's trace: the state after one round or iteration.
/// All values are global (identical on every rank).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// Seconds since the stage started.
    pub elapsed: f64,
    /// Particles present after this round.
    pub particles: u64,
    /// Packing fraction after this round.
    pub packing_fraction: f64,
    /// Overlapping pairs still present (None: not measured in this round;
    /// stored as NaN).
    pub overlapping_pairs: Option<u64>,
    /// Largest overlap, relative to the smaller radius of the pair (None: not
    /// measured; stored as NaN).
    pub max_overlap: Option<f64>,
    /// Particles deleted, added or moved in this round.
    pub changed: u64,
}

/// The trace of one stage.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTrace {
    /// Stage name (`insert`, `delete`, ...), used as the dataset name.
    pub name: String,
    /// Wall time of the whole stage, seconds (rank 0's clock).
    pub seconds: f64,
    /// One row per round or iteration.
    pub rows: Vec<TraceRow>,
}

/// The traces of every stage that ran, in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunTrace {
    pub stages: Vec<StageTrace>,
}

/// Times a stage and collects its rows.
#[derive(Debug)]
pub struct StageClock {
    name: String,
    start: Instant,
    /// Seconds the stage had run before this clock started (a resumed stage).
    before: f64,
    rows: Vec<TraceRow>,
}

impl StageClock {
    /// Starts timing stage `name`.
    pub fn start(name: &str) -> Self {
        StageClock {
            name: name.to_string(),
            start: Instant::now(),
            before: 0.0,
            rows: Vec::new(),
        }
    }

    /// Continues a stage that had run for `before` seconds and recorded
    /// `rows` (a relaxation resumed from its checkpoint).
    pub fn resumed(trace: StageTrace) -> Self {
        StageClock {
            name: trace.name,
            start: Instant::now(),
            before: trace.seconds,
            rows: trace.rows,
        }
    }

    /// The rows so far.
    pub fn rows(&self) -> &[TraceRow] {
        &self.rows
    }

    /// The stage so far, as it would be filed now.
    pub fn snapshot(&self) -> StageTrace {
        StageTrace {
            name: self.name.clone(),
            seconds: self.elapsed(),
            rows: self.rows.clone(),
        }
    }

    /// Seconds since the stage started.
    pub fn elapsed(&self) -> f64 {
        self.before + self.start.elapsed().as_secs_f64()
    }

    /// Appends a fully measured row stamped with the current elapsed time.
    pub fn row(
        &mut self,
        particles: u64,
        packing_fraction: f64,
        overlapping_pairs: u64,
        max_overlap: f64,
        changed: u64,
    ) {
        self.row_partial(
            particles,
            packing_fraction,
            Some(overlapping_pairs),
            Some(max_overlap),
            changed,
        );
    }

    /// Appends a row whose overlap figures may not have been measured.
    pub fn row_partial(
        &mut self,
        particles: u64,
        packing_fraction: f64,
        overlapping_pairs: Option<u64>,
        max_overlap: Option<f64>,
        changed: u64,
    ) {
        let elapsed = self.elapsed();
        self.rows.push(TraceRow {
            elapsed,
            particles,
            packing_fraction,
            overlapping_pairs,
            max_overlap,
            changed,
        });
    }

    /// Ends the stage and files its trace.
    pub fn finish(self, trace: &mut RunTrace) {
        let seconds = self.elapsed();
        trace.stages.push(StageTrace {
            name: self.name,
            seconds,
            rows: self.rows,
        });
    }
}
