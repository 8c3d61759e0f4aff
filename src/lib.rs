//! packgen: random sphere packings for DEM simulations, on one process or
//! many MPI ranks, with the same result either way.
//!
//! The pipeline runs one module per stage, each over the data in
//! [`particles`] laid out by [`plan`]:
//!
//! ```text
//! scene -> plan -> insert -> delete -> (refill) -> (to target) -> (relax) -> measure -> write
//! ```
//!
//! [`run::run`] drives it; `main.rs` only parses arguments and maps errors to
//! exit codes.

pub mod bed;
pub mod candidates;
pub mod checkpoint;
pub mod cli;
pub mod comm;
pub mod delete;
pub mod error;
pub mod export;
pub mod fault;
pub mod ghost;
pub mod grid;
pub mod insert;
pub mod levels;
pub mod measure;
pub mod near;
pub mod particles;
pub mod plan;
pub mod plan_cmd;
pub mod progress;
pub mod psd;
pub mod refill;
pub mod relax;
pub mod report;
pub mod rng;
pub mod run;
pub mod scene;
pub mod sizing;
pub mod trace;
pub mod write;

pub use error::{Error, Result};
pub use scene::Scene;
