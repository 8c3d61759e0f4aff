//! Reading checkpoints back (the layout is in `checkpoint.rs`): the
//! record, and the rows of a range of planes, so that a rank of any later
//! run reads exactly its own planes. One process, serial HDF5.

use std::ops::Range;
use std::path::Path;

use hdf5::types::VarLenUnicode;
use hdf5::File;

use super::checkpoint::{CheckpointData, CheckpointRecord, CHECKPOINT_FORMAT};
use crate::error::{Error, Result};
use crate::trace::{RunTrace, StageTrace, TraceRow};

/// What a checkpoint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckpointKind {
    /// A relaxation's spheres (`/particles`).
    Relaxation,
    /// A deletion's candidate states (`/candidates`).
    Deletion,
}

/// The kind of the checkpoint at `path`: None unless it is a readable
/// checkpoint of this format (the reader of its kind says what is wrong).
pub fn checkpoint_kind(path: &Path) -> Option<CheckpointKind> {
    let file = open(path).ok()?;
    if file.link_exists("candidates") {
        Some(CheckpointKind::Deletion)
    } else {
        Some(CheckpointKind::Relaxation)
    }
}

/// Reads the record of the deletion checkpoint at `path` (asking for the
/// state values `keys`) and the candidate states of `planes` (of a grid of
/// `n_planes`), with the candidates of each of those planes.
pub fn read_candidate_states(
    path: &Path,
    keys: &[&str],
    planes: Range<usize>,
    n_planes: usize,
) -> Result<(CheckpointRecord, Vec<u8>, Vec<u64>)> {
    let read = || {
        let file = open(path)?;
        if !file.link_exists("candidates") {
            return Err("it holds no candidate states (a relaxation's checkpoint?)".to_string());
        }
        let record = record(&file, keys)?;
        let (counts, rows) = plane_counts(&file, "candidates", &planes, n_planes)?;
        let ds = file
            .dataset("candidates/state")
            .map_err(|e| format!("/candidates/state: {e}"))?;
        let n: u64 = counts.iter().sum();
        if ds.shape() != [n as usize] {
            return Err(format!(
                "/candidates/state has shape {:?}, its plane counts add up to {n}",
                ds.shape()
            ));
        }
        let state = if rows.is_empty() {
            Vec::new()
        } else {
            ds.read_slice_1d::<u8, _>(rows.start as usize..rows.end as usize)
                .map_err(|e| format!("/candidates/state: {e}"))?
                .to_vec()
        };
        Ok((record, state, counts[planes.clone()].to_vec()))
    };
    read().map_err(|m| unusable(path, m))
}

/// Reads the record of the checkpoint at `path` and the rows of `planes`
/// (of a grid of `n_planes` planes of `plane_cells` cells each), asking for
/// the state values `keys`. One process, serial HDF5: every rank reads its
/// own planes.
pub fn read_checkpoint(
    path: &Path,
    keys: &[&str],
    planes: Range<usize>,
    (n_planes, plane_cells): (usize, usize),
) -> Result<(CheckpointRecord, CheckpointData)> {
    read(path, keys, planes, (n_planes, plane_cells)).map_err(|m| unusable(path, m))
}

/// The scene (TOML) and packgen version the checkpoint at `path` records.
pub fn read_checkpoint_scene(path: &Path) -> Result<(String, String)> {
    let head = || {
        let file = open(path)?;
        Ok((string(&file, "scene")?, string(&file, "packgen_version")?))
    };
    head().map_err(|m| unusable(path, m))
}

fn unusable(path: &Path, message: String) -> Error {
    Error::Input {
        path: path.to_path_buf(),
        message: format!("not a usable packgen checkpoint: {message}"),
    }
}

/// The file at `path`, once its format is a checkpoint's.
fn open(path: &Path) -> std::result::Result<File, String> {
    let file = File::open(path).map_err(|e| e.to_string())?;
    let format = string(&file, "format")?;
    if format != CHECKPOINT_FORMAT {
        return Err(format!("format {format:?}, expected {CHECKPOINT_FORMAT:?}"));
    }
    Ok(file)
}

/// The string attribute `name` of `file`.
fn string(file: &File, name: &str) -> std::result::Result<String, String> {
    file.attr(name)
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map(|s| s.as_str().to_owned())
        .map_err(|e| format!("attribute {name}: {e}"))
}

/// The record of an open checkpoint, asking for the state values `keys`.
fn record(file: &File, keys: &[&str]) -> std::result::Result<CheckpointRecord, String> {
    let string = |name: &str| string(file, name);
    let mut state = Vec::with_capacity(keys.len());
    for key in keys {
        let name = format!("state_{key}");
        let v = file
            .attr(&name)
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(|e| format!("attribute {name}: {e}"))?;
        state.push((key.to_string(), v));
    }
    let seconds: Vec<f64> = file
        .attr("stage_seconds")
        .and_then(|a| a.read_raw::<f64>())
        .map_err(|e| format!("attribute stage_seconds: {e}"))?;
    let stages = super::read::diagnostics(file)?;
    if stages.len() != seconds.len() {
        return Err(format!(
            "{} stage times for {} traced stages",
            seconds.len(),
            stages.len()
        ));
    }
    let trace = RunTrace {
        stages: stages
            .into_iter()
            .zip(seconds)
            .map(|((name, rows), seconds)| StageTrace {
                name,
                seconds,
                rows: rows.iter().map(trace_row).collect(),
            })
            .collect(),
    };
    Ok(CheckpointRecord {
        scene: string("scene")?,
        packgen_version: string("packgen_version")?,
        state,
        trace,
    })
}

/// The per-plane row counts `/GROUP/plane_count` of a grid of `n_planes`,
/// and the first and end rows of `planes` among all the rows.
fn plane_counts(
    file: &File,
    group: &str,
    planes: &Range<usize>,
    n_planes: usize,
) -> std::result::Result<(Vec<u64>, Range<u64>), String> {
    let name = format!("{group}/plane_count");
    let counts = file.dataset(&name).map_err(|e| format!("/{name}: {e}"))?;
    if counts.shape() != [n_planes] {
        return Err(format!(
            "/{name} has shape {:?}, this scene's grid has {n_planes} planes",
            counts.shape()
        ));
    }
    let counts: Vec<u64> = counts.read_raw().map_err(|e| e.to_string())?;
    counts
        .iter()
        .try_fold(0u64, |s, &c| s.checked_add(c))
        .ok_or("plane counts overflow")?;
    let start: u64 = counts[..planes.start].iter().sum();
    let end: u64 = start + counts[planes.clone()].iter().sum::<u64>();
    Ok((counts, start..end))
}

fn read(
    path: &Path,
    keys: &[&str],
    planes: Range<usize>,
    (n_planes, plane_cells): (usize, usize),
) -> std::result::Result<(CheckpointRecord, CheckpointData), String> {
    let file = open(path)?;
    if !file.link_exists("particles") {
        return Err("it holds no spheres (a deletion's checkpoint?)".into());
    }
    let record = record(&file, keys)?;
    let ds = |name: &str| file.dataset(name).map_err(|e| format!("/{name}: {e}"));
    let (counts, range) = plane_counts(&file, "particles", &planes, n_planes)?;
    let cells = ds("particles/cell_count")?;
    if cells.shape() != [n_planes * plane_cells] {
        return Err(format!(
            "/particles/cell_count has shape {:?}, this scene's grid has {} cells",
            cells.shape(),
            n_planes * plane_cells
        ));
    }
    let cell_count = cells
        .read_slice_1d::<u32, _>(planes.start * plane_cells..planes.end * plane_cells)
        .map_err(|e| format!("/particles/cell_count: {e}"))?
        .to_vec();
    for (p, per_plane) in planes.clone().zip(cell_count.chunks(plane_cells.max(1))) {
        if per_plane.iter().map(|&c| u64::from(c)).sum::<u64>() != counts[p] {
            return Err(format!(
                "the cell counts of plane {p} do not add up to its rows"
            ));
        }
    }
    let n: u64 = counts.iter().sum();
    let rows = range.start as usize..range.end as usize;
    let shape = |name: &str, width: Option<usize>| -> std::result::Result<hdf5::Dataset, String> {
        let d = ds(name)?;
        let want: Vec<usize> = match width {
            Some(w) => vec![n as usize, w],
            None => vec![n as usize],
        };
        if d.shape() != want {
            return Err(format!(
                "/{name} has shape {:?}, expected {want:?}",
                d.shape()
            ));
        }
        Ok(d)
    };
    let mut out = CheckpointData {
        cell_count,
        ..CheckpointData::default()
    };
    if rows.is_empty() {
        // Still check the shapes, so that a damaged file fails on every rank.
        shape("particles/position", Some(3))?;
        shape("particles/id", None)?;
        shape("particles/velocity", Some(3))?;
        return Ok((record, out));
    }
    fn err(name: &'static str) -> impl Fn(hdf5::Error) -> String {
        move |e| format!("/{name}: {e}")
    }
    let p = shape("particles/position", Some(3))?
        .read_slice_2d::<f64, _>((rows.clone(), ..))
        .map_err(err("particles/position"))?;
    out.position = p.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    out.id = shape("particles/id", None)?
        .read_slice_1d::<u64, _>(rows.clone())
        .map_err(err("particles/id"))?
        .to_vec();
    if file.link_exists("particles/radius") {
        out.radius = shape("particles/radius", None)?
            .read_slice_1d::<f64, _>(rows.clone())
            .map_err(err("particles/radius"))?
            .to_vec();
    }
    let v = shape("particles/velocity", Some(3))?
        .read_slice_2d::<f32, _>((rows, ..))
        .map_err(err("particles/velocity"))?;
    out.velocity = v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    Ok((record, out))
}

/// A diagnostics row back as a trace row (NaN: not measured).
fn trace_row(r: &[f64; 6]) -> TraceRow {
    TraceRow {
        elapsed: r[0],
        particles: r[1] as u64,
        packing_fraction: r[2],
        overlapping_pairs: (!r[3].is_nan()).then_some(r[3] as u64),
        max_overlap: (!r[4].is_nan()).then_some(r[4]),
        changed: r[5] as u64,
    }
}
