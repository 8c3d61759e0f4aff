//! When and where a run checkpoints (`--checkpoint-every`, `--checkpoint`),
//! for the stages that do (relaxation iterations, deletion rounds), and
//! what every checkpoint is checked for before a resume: a readable file
//! of this packgen version. What a stage's checkpoint holds is the
//! stage's (`crate::relax::checkpoint`, `crate::delete::checkpoint`); the
//! file format is `crate::write`'s.

use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::trace::RunTrace;
use std::path::PathBuf;
use std::time::Instant;

/// What a run checkpoints, and where (identical on every rank).
#[derive(Debug, Clone)]
pub struct Checkpointing {
    /// A checkpoint after the first iteration that ends this many seconds
    /// (rank 0's clock) after the previous one.
    pub every: f64,
    pub path: PathBuf,
    /// The resolved scene (`Scene::to_toml`).
    pub scene: String,
    /// The stages before the checkpointing one (insert, to_target).
    pub prior: RunTrace,
    /// Candidates inserted (for the summary).
    pub candidates: u64,
    /// MPI-IO hints for the checkpoint writes (the scene's `mpiio_hint`).
    pub hints: Vec<(String, String)>,
}

/// The clock that says when a checkpoint is due: rank 0's, for every rank.
#[derive(Debug)]
pub struct Due {
    every: f64,
    last: Instant,
}

impl Due {
    /// A clock started now, due every `every` seconds.
    pub fn new(every: f64) -> Self {
        Due {
            every,
            last: Instant::now(),
        }
    }

    /// True on every rank when rank 0's clock has run `every` seconds since
    /// the start or the last [`Self::restart`]. Collective.
    pub fn due(&self, comm: &dyn Comm) -> bool {
        let mine = comm.rank() == 0 && self.last.elapsed().as_secs_f64() >= self.every;
        comm.max_u64(mine as u64) > 0
    }

    /// Starts the interval again (after a checkpoint is written).
    pub fn restart(&mut self) {
        self.last = Instant::now();
    }
}

/// Refuses a checkpoint written by another packgen version (which may
/// compute other bits).
fn check_version(written_by: &str, path: &std::path::Path) -> Result<()> {
    let version = env!("CARGO_PKG_VERSION");
    if written_by == version {
        return Ok(());
    }
    Err(Error::Input {
        path: path.to_path_buf(),
        message: format!(
            "written by packgen {written_by}, this is packgen {version}: start the run again"
        ),
    })
}

/// Refuses a checkpoint's `record` unless this version wrote it for
/// `scene` (the resolved scene's TOML), naming the first key that differs.
pub fn check_record(
    record: &crate::write::CheckpointRecord,
    scene: &str,
    path: &std::path::Path,
) -> Result<()> {
    check_version(&record.packgen_version, path)?;
    check_scene(&record.scene, scene, path)
}

/// Refuses a checkpoint written for the scene `recorded` (TOML) unless it
/// is `scene`, naming the first key that differs.
pub fn check_scene(recorded: &str, scene: &str, path: &std::path::Path) -> Result<()> {
    match crate::scene::differing_key(recorded, scene) {
        None => Ok(()),
        Some(d) => Err(Error::invalid(
            d.field(),
            format!(
                "{} differs from the checkpoint's {} ({}): resume with the scene the checkpoint was written for, or start again",
                d.now, d.then, path.display()
            ),
        )),
    }
}

/// The resolved scene (TOML) the checkpoint at `path` was written for,
/// after checking that it is a checkpoint of this version. Every rank gets
/// the same `Ok` or `Err`. Collective.
pub fn read_scene(path: &std::path::Path, comm: &dyn Comm) -> Result<String> {
    let local = (|| {
        if !path.is_file() {
            return Err(Error::Input {
                path: path.to_path_buf(),
                message: "no checkpoint here (write one with --checkpoint-every SECONDS)".into(),
            });
        }
        let (scene, version) = crate::write::read_checkpoint_scene(path)?;
        check_version(&version, path)?;
        Ok(scene)
    })();
    if comm.any(local.is_err()) {
        return Err(local.err().unwrap_or_else(|| Error::Input {
            path: path.to_path_buf(),
            message: "not a usable packgen checkpoint (on another rank)".into(),
        }));
    }
    local
}
