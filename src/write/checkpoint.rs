//! Checkpoint files: a relaxation's state, written collectively and
//! atomically, and read back by rows of cell planes for any rank count.
//!
//! # File layout
//!
//! A relaxation's checkpoint holds its spheres:
//!
//! ```text
//! /particles/position     (N, 3) f64   canonical order (cell along the slab axis, then id)
//! /particles/id           (N)    u64
//! /particles/radius       (N)    f64   only when the radii vary
//! /particles/velocity     (N, 3) f32
//! /particles/plane_count  (P)    u64   rows per cell plane: plane p's rows follow plane p-1's
//! /particles/cell_count   (C)    u32   rows per cell (global cell order): the cell each row
//!                                      is binned in, which may lag behind its centre
//! ```
//!
//! A deletion's checkpoint holds one state byte per candidate instead (the
//! candidates themselves are a function of the scene, and are drawn again):
//!
//! ```text
//! /candidates/state       (N)    u8    canonical order (global cell order, then the
//!                                      candidate's index in its cell)
//! /candidates/plane_count (P)    u64   candidates per cell plane
//! ```
//!
//! Both kinds also hold:
//!
//! ```text
//! /diagnostics/<stage>    the trace so far, as in a packing file
//! root attributes         format = "packgen checkpoint 3", packgen_version, scene (TOML),
//!                         stage_seconds (f64 per stage), state_<name> (u64 each)
//! ```
//!
//! The rows are in the order of the cells they are binned in (then id),
//! so the rows of a range of planes are one range of rows: a rank of any
//! later run reads exactly its own planes and cells (`read_checkpoint`,
//! `read_candidate_states`). The state is a list of named `u64` values (floats
//! as their bits), so it round-trips exactly; this module does not know
//! what they mean (`crate::relax::checkpoint` does).
//!
//! The file is written as `.<name>.partial` and renamed over the previous
//! checkpoint once every rank has closed it, so a kill at any moment leaves
//! either the previous checkpoint or the new one, whole. SIGINT and SIGTERM
//! during the write remove the partial file (as for a packing, see the
//! `signals` module); the previous checkpoint stays.

use std::fs;
use std::ops::Range;
use std::path::Path;

use hdf5::File;

use super::metadata::{
    array_attr, root_seconds, scalar_attr, stage_names, str_attr, write_diagnostics, Stages,
};
use super::signals::Cleanup;
use super::transfer::Transfer;
use super::{agree_with_root, column, sync_file, temporary_path, write_temporary, Layout};
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::trace::RunTrace;

/// The `format` attribute of a checkpoint. 3: algorithm 1's bands halved
/// (`delete::greedy::band_count`), so a band index of a checkpoint of
/// format 2 would name other candidates.
pub const CHECKPOINT_FORMAT: &str = "packgen checkpoint 3";

/// One rank's rows of a checkpoint, in the order of their cells.
#[derive(Debug, Clone, Copy)]
pub struct CheckpointRows<'a> {
    pub position: &'a [[f64; 3]],
    pub id: &'a [u64],
    /// None when every sphere has the same radius (the scene gives it).
    pub radius: Option<&'a [f64]>,
    pub velocity: &'a [[f32; 3]],
    /// Rows of each of this rank's planes, from plane `first_plane` on.
    pub plane_counts: &'a [u64],
    /// Rows binned in each of this rank's cells, in global cell order.
    pub cell_counts: &'a [u32],
    pub first_plane: usize,
    /// Planes of the whole grid.
    pub planes: usize,
}

/// One rank's candidate states of a deletion checkpoint, in the order of
/// their cells.
#[derive(Debug, Clone, Copy)]
pub struct StateRows<'a> {
    /// The states of this rank's owned candidates.
    pub state: &'a [u8],
    /// The bits of a state that are written (the rest are cleared).
    pub mask: u8,
    /// Candidates of each of this rank's planes, from plane `first_plane` on.
    pub plane_counts: &'a [u64],
    pub first_plane: usize,
    /// Planes of the whole grid.
    pub planes: usize,
}

/// What a checkpoint holds besides its record: a relaxation's spheres or a
/// deletion's candidate states.
#[derive(Debug, Clone, Copy)]
pub enum CheckpointBody<'a> {
    Particles(CheckpointRows<'a>),
    Candidates(StateRows<'a>),
}

impl CheckpointBody<'_> {
    /// Rows this rank writes, and cell counts (none for candidates).
    fn lengths(&self) -> (usize, usize) {
        match self {
            CheckpointBody::Particles(rows) => (rows.position.len(), rows.cell_counts.len()),
            CheckpointBody::Candidates(rows) => (rows.state.len(), 0),
        }
    }

    /// True when the columns agree with each other.
    fn consistent(&self) -> bool {
        match self {
            CheckpointBody::Particles(rows) => {
                let n = rows.position.len();
                rows.id.len() == n
                    && rows.velocity.len() == n
                    && rows.radius.is_none_or(|r| r.len() == n)
                    && rows.plane_counts.iter().sum::<u64>() == n as u64
                    && rows.cell_counts.iter().map(|&c| u64::from(c)).sum::<u64>() == n as u64
            }
            CheckpointBody::Candidates(rows) => {
                rows.plane_counts.iter().sum::<u64>() == rows.state.len() as u64
            }
        }
    }
}

/// What a checkpoint records besides the rows (identical on every rank).
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointRecord {
    /// The resolved scene, TOML.
    pub scene: String,
    pub packgen_version: String,
    /// Named values (floats as `f64::to_bits`).
    pub state: Vec<(String, u64)>,
    /// The stages so far, the relaxation's rows up to the checkpoint.
    pub trace: RunTrace,
}

/// The rows of a range of planes, read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CheckpointData {
    pub position: Vec<[f64; 3]>,
    pub id: Vec<u64>,
    /// Empty when the checkpoint holds no radii.
    pub radius: Vec<f64>,
    pub velocity: Vec<[f32; 3]>,
    /// Rows binned in each cell of the planes read (global cell order).
    pub cell_count: Vec<u32>,
}

/// Writes a checkpoint to `path` (over a previous one, atomically).
/// Collective: every rank passes its rows, the same `record` and the same
/// MPI-IO `hints` (as for a packing, see [`super::write_packing`]).
pub fn write_checkpoint(
    path: &Path,
    comm: &dyn Comm,
    body: &CheckpointBody,
    record: &CheckpointRecord,
    hints: &[(String, String)],
) -> Result<()> {
    let fail = |message: String| Error::Write {
        path: path.to_path_buf(),
        message,
    };
    if comm.any(!body.consistent()) {
        return Err(fail("inconsistent checkpoint columns".into()));
    }
    let tmp = temporary_path(path)?;
    let cleanup = Cleanup::install([&tmp, &tmp], [&tmp, &tmp], comm.rank());
    let (n, n_cells) = body.lengths();
    let layout = Layout::new(comm, n);
    let cells = Layout::new(comm, n_cells);
    let stages = Stages {
        names: stage_names(&record.trace),
        seconds: root_seconds(comm, &record.trace),
    };
    write_temporary(&tmp, comm, &layout, hints, "checkpoint write", |file| {
        fill(file, (&layout, &cells), body, record, &stages)
    })
    .map_err(fail)?;
    let renamed = if layout.root {
        sync_file(&tmp)
            .and_then(|()| fs::rename(&tmp, path))
            .map_err(|e| {
                let _ = fs::remove_file(&tmp);
                format!("renaming the checkpoint into place: {e}")
            })
    } else {
        Ok(())
    };
    drop(cleanup);
    agree_with_root(comm, renamed, || {
        "rank 0 could not rename the checkpoint".into()
    })
    .map_err(fail)
}

/// Fills the checkpoint file: rows (laid out as `layout`, the cell counts
/// as `cells`), diagnostics and record. Collective.
fn fill(
    file: &File,
    layouts: (&Layout, &Layout),
    body: &CheckpointBody,
    record: &CheckpointRecord,
    stages: &Stages,
) -> hdf5::Result<()> {
    let xfer = Transfer::new(layouts.0.collective)?;
    // Every handle is closed before the file (MPI-IO refuses to close a
    // file with objects open).
    match body {
        CheckpointBody::Particles(rows) => fill_particles(file, &xfer, layouts, rows)?,
        CheckpointBody::Candidates(rows) => fill_candidates(file, &xfer, layouts.0, rows)?,
    }
    write_diagnostics(file, &xfer, layouts.0, &record.trace, stages)?;
    str_attr(file, "format", CHECKPOINT_FORMAT)?;
    str_attr(file, "packgen_version", &record.packgen_version)?;
    str_attr(file, "scene", &record.scene)?;
    array_attr(file, "stage_seconds", &stages.seconds)?;
    for (name, value) in &record.state {
        scalar_attr(file, &format!("state_{name}"), *value)?;
    }
    Ok(())
}

/// Calls `write(first row in the file, local rows)` for each of the
/// blocks of `layout` (the same number on every rank: collective).
fn blocks_of(
    layout: &Layout,
    write: &dyn Fn(u64, Range<usize>) -> hdf5::Result<()>,
) -> hdf5::Result<()> {
    (0..layout.blocks).try_for_each(|b| {
        let r = layout.block(b);
        write(layout.offset + r.start as u64, r)
    })
}

/// `/particles`: a relaxation's spheres.
fn fill_particles(
    file: &File,
    xfer: &Transfer,
    (layout, cells): (&Layout, &Layout),
    rows: &CheckpointRows,
) -> hdf5::Result<()> {
    let n = layout.total as usize;
    let group = file.create_group("particles")?;
    let blocks = |write: &dyn Fn(u64, Range<usize>) -> hdf5::Result<()>| blocks_of(layout, write);
    let ds = column::<f64>(&group, "position", &[n, 3])?;
    let flat = rows.position.as_flattened();
    blocks(&|first, r| xfer.write_rows(&ds, first, &flat[3 * r.start..3 * r.end], 3))?;
    drop(ds);
    let ds = column::<u64>(&group, "id", &[n])?;
    blocks(&|first, r| xfer.write_rows(&ds, first, &rows.id[r], 1))?;
    drop(ds);
    if let Some(radius) = rows.radius {
        let ds = column::<f64>(&group, "radius", &[n])?;
        blocks(&|first, r| xfer.write_rows(&ds, first, &radius[r], 1))?;
    }
    let ds = column::<f32>(&group, "velocity", &[n, 3])?;
    let flat = rows.velocity.as_flattened();
    blocks(&|first, r| xfer.write_rows(&ds, first, &flat[3 * r.start..3 * r.end], 3))?;
    drop(ds);
    let ds = column::<u64>(&group, "plane_count", &[rows.planes])?;
    xfer.write_rows(&ds, rows.first_plane as u64, rows.plane_counts, 1)?;
    drop(ds);
    let ds = column::<u32>(&group, "cell_count", &[cells.total as usize])?;
    blocks_of(cells, &|first, r| {
        xfer.write_rows(&ds, first, &rows.cell_counts[r], 1)
    })
}

/// `/candidates`: a deletion's states, masked one block at a time (no
/// copy of the whole column).
fn fill_candidates(
    file: &File,
    xfer: &Transfer,
    layout: &Layout,
    rows: &StateRows,
) -> hdf5::Result<()> {
    let group = file.create_group("candidates")?;
    let ds = column::<u8>(&group, "state", &[layout.total as usize])?;
    blocks_of(layout, &|first, r| {
        let masked: Vec<u8> = rows.state[r].iter().map(|s| s & rows.mask).collect();
        xfer.write_rows(&ds, first, &masked, 1)
    })?;
    drop(ds);
    let ds = column::<u64>(&group, "plane_count", &[rows.planes])?;
    xfer.write_rows(&ds, rows.first_plane as u64, rows.plane_counts, 1)
}
