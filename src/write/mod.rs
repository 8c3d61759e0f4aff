//! Output: one HDF5 file per run, written by all ranks together, plus an
//! XDMF sidecar for ParaView.
//!
//! # File layout
//!
//! ```text
//! /particles/position   (N, 3) f64   canonical order: rank r's block after ranks < r
//! /particles/radius     (N)    f64   (a uniform radius is still stored per particle)
//! /particles/id         (N)    u64
//! /xdmf/connectivity    (N)    i32 (i64 when N > 2^31)   0..N, the sidecar's Polyvertex cells
//! /diagnostics/<stage>  (rows, 6) f64, attribute `columns` = DIAGNOSTIC_COLUMNS;
//!                       group attribute `stages` = the stage datasets, comma-separated, in run order
//! root attributes       box_lo, box_hi (3 f64), periodic (3 u8), seed, n_particles,
//!                       n_ranks, overlapping_pairs (u64), packing_fraction, max_overlap,
//!                       target_fraction (f64, only when set), algorithm, packgen_version,
//!                       scene, stages_run (UTF-8 strings), time_<stage> (f64 seconds),
//!                       d10_d50_d90_mass, d10_d50_d90_number (3 f64 diameters),
//!                       diameter_mean_sd (2 f64, by number; all three only
//!                       when the radii are not all equal)
//! ```
//!
//! Strings are variable-length UTF-8 scalars, which h5py returns as `str`.
//!
//! # Parallel writing
//!
//! Every rank calls [`write_packing`] with its own block. Creating the file,
//! its groups, datasets and attributes is collective (identical calls with
//! identical values on every rank). Each rank writes its rows at the offset
//! given by an exclusive scan of the counts. When the ranks share the file
//! ([`Comm::parallel_io`]), it is opened with the MPI-IO driver and every row
//! transfer is a collective `H5Dwrite` (see the `transfer` module); the
//! column is sent in blocks of at most [`BLOCK_ROWS`] rows, every rank making
//! the same number of calls (a rank out of rows joins with an empty
//! selection). One process uses plain serial HDF5. MPI-IO hints
//! (`--mpiio-hint`) go on the file access property list as its MPI_Info
//! and are read back from the open file (the `access` module); they change
//! how the bytes reach the disk, not which bytes.
//!
//! # Atomic output
//!
//! The file is written as `.<name>.partial` next to `path`, closed on every
//! rank, and renamed to `path` by rank 0 once all ranks succeeded, after the
//! sidecar (also written under a temporary name) is complete. On failure the
//! temporaries are removed and `path` is left as it was. So they are when
//! SIGINT or SIGTERM arrives during the write (the `signals` module: exit
//! status 128 + signal, no `.partial` left, and no new output either).
//!
//! A rank whose HDF5 calls fail while the others succeed cannot be rescued:
//! the others wait in the next collective call. In practice HDF5 failures
//! (missing directory, full disk, bad attribute) hit all ranks alike.

mod access;
mod checkpoint;
mod checkpoint_read;
mod metadata;
mod read;
mod signals;
mod transfer;
mod xdmf;

use std::fs;
use std::path::{Path, PathBuf};

use hdf5::dataset::FillTime;
use hdf5::{Dataset, File, Group, H5Type};

pub use access::AppliedHints;
pub use checkpoint::{
    write_checkpoint, CheckpointBody, CheckpointData, CheckpointRecord, CheckpointRows, StateRows,
};
pub use checkpoint_read::{
    checkpoint_kind, read_candidate_states, read_checkpoint, read_checkpoint_scene, CheckpointKind,
};
pub use metadata::{
    FileAttributes, DIAGNOSTIC_COLUMNS, DIAMETER_MEAN_SD, PASSING_MASS, PASSING_NUMBER,
};
pub(crate) use read::array as read_array;
pub use read::{read_packing, PackingFile};
pub use xdmf::sidecar_path;

use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::trace::RunTrace;
use metadata::{agree_on_metadata, stage_names, write_attributes, write_diagnostics, Stages};
use signals::Cleanup;
use transfer::Transfer;
use xdmf::Connectivity;

/// Rows per `H5Dwrite` call: bounds the memory for generated columns
/// (uniform radius, connectivity) and keeps each MPI-IO transfer far below
/// MPI's 2 GiB count limit.
pub const BLOCK_ROWS: usize = 1 << 20;

/// The radius column of a rank's particles.
#[derive(Debug, Clone, Copy)]
pub enum RadiusColumn<'a> {
    /// Every particle has this radius.
    Uniform(f64),
    /// One radius per particle.
    PerParticle(&'a [f64]),
}

/// One rank's particles, in canonical order.
#[derive(Debug, Clone, Copy)]
pub struct LocalParticles<'a> {
    pub position: &'a [[f64; 3]],
    pub radius: RadiusColumn<'a>,
    pub id: &'a [u64],
}

/// The temporary name `path` is written under before it is renamed into
/// place: `.<file name>.partial` in the same directory.
pub fn temporary_path(path: &Path) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| Error::Write {
        path: path.to_path_buf(),
        message: "the output path has no file name".into(),
    })?;
    let mut tmp = std::ffi::OsString::from(".");
    tmp.push(name);
    tmp.push(".partial");
    Ok(path.with_file_name(tmp))
}

/// Writes the packing to `path` (HDF5) and its sidecar
/// [`sidecar_path`]`(path)` (XDMF). Collective: every rank calls it with its
/// own particles and identical `attrs` and `trace`; every rank gets the same
/// `Ok` or `Err`. Overwrites existing files (the caller has checked that this
/// is allowed). `hints` (key, value: MPI-IO hints, the same on every rank)
/// go to MPI-IO when the ranks share the file; the `Ok` tells what the file
/// access property list held of them.
pub fn write_packing(
    path: &Path,
    comm: &dyn Comm,
    particles: &LocalParticles,
    attrs: &FileAttributes,
    trace: &RunTrace,
    hints: &[(String, String)],
) -> Result<AppliedHints> {
    let fail = |message: String| Error::Write {
        path: path.to_path_buf(),
        message,
    };

    // Checks that need no communication, then agreement on them, so that
    // every rank returns before any collective HDF5 call or none does.
    let local = check_particles(particles);
    if comm.any(local.is_err()) {
        return Err(fail(
            local
                .err()
                .unwrap_or_else(|| "invalid particles on another rank".into()),
        ));
    }
    if comm.size() > 1 && !comm.parallel_io() {
        return Err(fail("several ranks without parallel file access".into()));
    }
    let sidecar = sidecar_path(path);
    if sidecar == path {
        return Err(fail(
            "the output path must not end in .xmf (that is the sidecar's name)".into(),
        ));
    }
    let h5_tmp = temporary_path(path)?;
    let xmf_tmp = temporary_path(&sidecar)?;
    // From here until this function returns, SIGINT and SIGTERM remove the
    // temporaries (see the `signals` module).
    let cleanup = Cleanup::install([&h5_tmp, &xmf_tmp], [path, &sidecar], comm.rank());

    let layout = Layout::new(comm, particles.position.len());
    if attrs.n_particles != layout.total {
        return Err(fail(format!(
            "n_particles is {} but the ranks hold {} particles",
            attrs.n_particles, layout.total
        )));
    }
    let seconds = agree_on_metadata(comm, attrs, trace).map_err(fail)?;
    let stages = Stages {
        names: stage_names(trace),
        seconds,
    };

    let applied = write_temporary(&h5_tmp, comm, &layout, hints, "write", |file| {
        fill(file, &layout, particles, attrs, trace, &stages)
    })
    .map_err(fail)?;

    let published = if layout.root {
        publish(path, &h5_tmp, &sidecar, &xmf_tmp, layout.total, &cleanup)
    } else {
        Ok(())
    };
    // Also the barrier after the renames: no rank returns before the files exist.
    agree_with_root(comm, published, || {
        fail("rank 0 could not rename the output".into())
    })?;
    Ok(applied)
}

/// Every rank's copy of rank 0's outcome of a step only rank 0 takes (the
/// others pass `Ok`): rank 0's error on rank 0, `elsewhere()` on the
/// others. Collective, and a barrier: no rank returns before rank 0 is done.
fn agree_with_root<E>(
    comm: &dyn Comm,
    outcome: std::result::Result<(), E>,
    elsewhere: impl FnOnce() -> E,
) -> std::result::Result<(), E> {
    if comm.any(outcome.is_err()) {
        return Err(outcome.err().unwrap_or_else(elsewhere));
    }
    Ok(())
}

/// Creates the HDF5 file `tmp` on every rank (shared through MPI-IO with
/// `hints` when the ranks share file I/O, see [`access::create_file`]),
/// fills it with `fill` and closes it. Collective; every rank returns the
/// same `Ok` or `Err`: if any rank failed, rank 0 removes `tmp`, and no
/// rank returns before that. The error is the rank's own HDF5 error, or,
/// where this rank succeeded, that the `what` failed on another rank.
fn write_temporary(
    tmp: &Path,
    comm: &dyn Comm,
    layout: &Layout,
    hints: &[(String, String)],
    what: &str,
    fill: impl FnOnce(&File) -> hdf5::Result<()>,
) -> std::result::Result<AppliedHints, String> {
    let written = access::create_file(tmp, comm, hints).and_then(|(file, applied)| {
        fill(&file)?;
        // Every handle inside the file is closed by now; report a failing
        // close (the last flush) instead of ignoring it in a drop.
        file.close()?;
        Ok(applied)
    });
    // Every rank has closed the file (or failed to); this is the barrier.
    if comm.any(written.is_err()) {
        if layout.root {
            let _ = fs::remove_file(tmp);
        }
        comm.sum_u64(0);
        return Err(match written {
            Err(e) => format!("HDF5: {e}"),
            Ok(_) => format!("the {what} failed on another rank"),
        });
    }
    written.map_err(|e| format!("HDF5: {e}"))
}

/// Flushes the closed file at `path` to disk. HDF5 does not on close; a
/// caller does it before a rename makes the file visible, so that a crash
/// cannot leave a renamed but partial file.
fn sync_file(path: &Path) -> std::io::Result<()> {
    fs::File::open(path).and_then(|f| f.sync_all())
}

/// Where this rank's rows go, and how many transfer calls every rank makes.
struct Layout {
    /// N, over all ranks.
    total: u64,
    /// This rank's first row.
    offset: u64,
    /// This rank's row count.
    local: usize,
    /// `H5Dwrite` calls per particle column, the same on every rank.
    blocks: usize,
    root: bool,
    collective: bool,
}

impl Layout {
    /// The layout of `local` rows on this rank, after the lower ranks' rows.
    /// Collective.
    fn new(comm: &dyn Comm, local: usize) -> Layout {
        let n = local as u64;
        Layout {
            total: comm.sum_u64(n),
            offset: comm.exclusive_scan_u64(n),
            local,
            blocks: comm.max_u64(n.div_ceil(BLOCK_ROWS as u64)) as usize,
            root: comm.rank() == 0,
            collective: comm.parallel_io(),
        }
    }

    /// This rank's rows in block `b`: a range of local row indices (empty
    /// once this rank has written all its rows).
    fn block(&self, b: usize) -> std::ops::Range<usize> {
        let start = (b * BLOCK_ROWS).min(self.local);
        start..(start + BLOCK_ROWS).min(self.local)
    }
}

fn check_particles(p: &LocalParticles) -> std::result::Result<(), String> {
    let n = p.position.len();
    if p.id.len() != n {
        return Err(format!("{n} positions but {} ids", p.id.len()));
    }
    if let RadiusColumn::PerParticle(r) = p.radius {
        if r.len() != n {
            return Err(format!("{n} positions but {} radii", r.len()));
        }
    }
    Ok(())
}

/// Fills the packing file: particles, connectivity, diagnostics and
/// attributes. Collective.
fn fill(
    file: &File,
    layout: &Layout,
    particles: &LocalParticles,
    attrs: &FileAttributes,
    trace: &RunTrace,
    stages: &Stages,
) -> hdf5::Result<()> {
    let xfer = Transfer::new(layout.collective)?;
    let n = layout.total as usize;

    let group = file.create_group("particles")?;
    let position = column::<f64>(&group, "position", &[n, 3])?;
    let flat = particles.position.as_flattened();
    for b in 0..layout.blocks {
        let rows = layout.block(b);
        let first = layout.offset + rows.start as u64;
        xfer.write_rows(&position, first, &flat[3 * rows.start..3 * rows.end], 3)?;
    }
    drop(position);

    let radius = column::<f64>(&group, "radius", &[n])?;
    match particles.radius {
        RadiusColumn::PerParticle(r) => {
            for b in 0..layout.blocks {
                let rows = layout.block(b);
                let first = layout.offset + rows.start as u64;
                xfer.write_rows(&radius, first, &r[rows.clone()], 1)?;
            }
        }
        RadiusColumn::Uniform(r) => {
            let buf = vec![r; layout.local.min(BLOCK_ROWS)];
            for b in 0..layout.blocks {
                let rows = layout.block(b);
                let first = layout.offset + rows.start as u64;
                xfer.write_rows(&radius, first, &buf[..rows.len()], 1)?;
            }
        }
    }
    drop(radius);

    let id = column::<u64>(&group, "id", &[n])?;
    for b in 0..layout.blocks {
        let rows = layout.block(b);
        let first = layout.offset + rows.start as u64;
        xfer.write_rows(&id, first, &particles.id[rows.clone()], 1)?;
    }
    drop(id);
    drop(group);

    let group = file.create_group("xdmf")?;
    match Connectivity::for_count(layout.total) {
        Connectivity::Int32 => write_connectivity::<i32>(&group, &xfer, layout)?,
        Connectivity::Int64 => write_connectivity::<i64>(&group, &xfer, layout)?,
    }
    drop(group);

    write_diagnostics(file, &xfer, layout, trace, stages)?;
    write_attributes(file, attrs, stages)
}

/// A fixed-size dataset for a column the ranks fill completely (no fill
/// values are written first).
fn column<T: H5Type>(group: &Group, name: &str, shape: &[usize]) -> hdf5::Result<Dataset> {
    group
        .new_dataset::<T>()
        .shape(shape)
        .fill_time(FillTime::Never)
        .create(name)
}

/// `/xdmf/connectivity`: row i holds i, generated one block at a time.
fn write_connectivity<T>(group: &Group, xfer: &Transfer, layout: &Layout) -> hdf5::Result<()>
where
    T: H5Type + Copy + TryFrom<u64>,
{
    let ds = column::<T>(group, "connectivity", &[layout.total as usize])?;
    let mut buf: Vec<T> = Vec::with_capacity(layout.local.min(BLOCK_ROWS));
    for b in 0..layout.blocks {
        let rows = layout.block(b);
        let first = layout.offset + rows.start as u64;
        buf.clear();
        for i in 0..rows.len() as u64 {
            let index = T::try_from(first + i).map_err(|_| "connectivity index out of range")?;
            buf.push(index);
        }
        xfer.write_rows(&ds, first, &buf, 1)?;
    }
    Ok(())
}

/// Rank 0, after every rank closed the HDF5 file: writes the sidecar under a
/// temporary name, then renames the HDF5 file and the sidecar into place.
/// On failure removes what it wrote, so that neither final name appears.
fn publish(
    path: &Path,
    h5_tmp: &Path,
    sidecar: &Path,
    xmf_tmp: &Path,
    n: u64,
    cleanup: &Cleanup,
) -> Result<()> {
    let fail = |at: &Path, what: &str, e: std::io::Error| Error::Write {
        path: at.to_path_buf(),
        message: format!("{what}: {e}"),
    };
    let h5_name = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let text = xdmf::render(&h5_name, n, Connectivity::for_count(n));
    if let Err(e) = sync_file(h5_tmp).and_then(|()| xdmf::write_file(xmf_tmp, &text)) {
        let _ = fs::remove_file(xmf_tmp);
        let _ = fs::remove_file(h5_tmp);
        return Err(fail(sidecar, "writing the XDMF sidecar", e));
    }
    // A signal now waits until both names are in place (or neither).
    cleanup.start_renames();
    if let Err(e) = fs::rename(h5_tmp, path) {
        let _ = fs::remove_file(xmf_tmp);
        let _ = fs::remove_file(h5_tmp);
        cleanup.finish_renames(false);
        return Err(fail(path, "renaming the finished file into place", e));
    }
    if let Err(e) = fs::rename(xmf_tmp, sidecar) {
        let _ = fs::remove_file(xmf_tmp);
        let _ = fs::remove_file(path);
        cleanup.finish_renames(false);
        return Err(fail(sidecar, "renaming the XDMF sidecar into place", e));
    }
    cleanup.finish_renames(true);
    // Make the renames durable (best effort: not every file system allows
    // opening a directory).
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests;
