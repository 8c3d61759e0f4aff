//! What a file says about its run, the same on every rank: the root
//! attributes ([`FileAttributes`]), the stage names and times, the
//! `/diagnostics` trace rows, the attribute writers, and the check that every
//! rank passed the same of all this before any of it is created.

use hdf5::types::VarLenUnicode;
use hdf5::{File, H5Type, Location};

use super::transfer::Transfer;
use super::Layout;
use crate::comm::Comm;
use crate::trace::RunTrace;

/// The column names of a `/diagnostics/<stage>` dataset (its `columns` attribute).
pub const DIAGNOSTIC_COLUMNS: &str =
    "elapsed,particles,packing_fraction,overlapping_pairs,max_overlap,changed";

/// The root attributes of a packing file. Must be identical on every rank.
#[derive(Debug, Clone, PartialEq)]
pub struct FileAttributes {
    pub box_lo: [f64; 3],
    pub box_hi: [f64; 3],
    pub periodic: [u8; 3],
    pub seed: u64,
    pub algorithm: String,
    pub packing_fraction: f64,
    pub target_fraction: Option<f64>,
    /// Must equal the sum of the ranks' particle counts.
    pub n_particles: u64,
    pub n_ranks: u64,
    pub packgen_version: String,
    /// The resolved scene as TOML text.
    pub scene: String,
    pub max_overlap: f64,
    pub overlapping_pairs: u64,
    /// The stages that ran, e.g. `insert,delete`.
    pub stages_run: String,
    /// d10, d50, d90 by mass and by number (None: one radius).
    pub passing: Option<crate::psd::passing::Passing>,
    /// A settled bed's bulk fraction (NaN: too shallow for one), free
    /// surface and height (`--gravity`, see [`crate::bed`]).
    pub bed: Option<[f64; 3]>,
}

/// What the file records per stage, the same on every rank.
pub(super) struct Stages {
    /// Dataset and attribute names, see [`stage_names`].
    pub(super) names: Vec<String>,
    /// Wall time of each stage by rank 0's clock.
    pub(super) seconds: Vec<f64>,
}

/// Checks that every rank passed the same attributes and trace (HDF5
/// metadata must be created identically everywhere, or the file is
/// corrupt), and returns rank 0's stage times, which the ranks measured each
/// on their own clock. The rows' `elapsed` times are not compared: rank 0
/// alone writes the rows. Collective.
pub(super) fn agree_on_metadata(
    comm: &dyn Comm,
    attrs: &FileAttributes,
    trace: &RunTrace,
) -> std::result::Result<Vec<f64>, String> {
    use std::hash::{DefaultHasher, Hash, Hasher};

    let differs = |value: u64| comm.any(comm.max_u64(value) != value);
    let stages = trace.stages.len() as u64;
    if differs(stages) {
        return Err("the ranks passed traces with different numbers of stages".into());
    }
    // `DefaultHasher::new` is deterministic within one build, and every rank
    // runs the same binary.
    let mut h = DefaultHasher::new();
    let a = attrs;
    (
        a.box_lo.map(f64::to_bits),
        a.box_hi.map(f64::to_bits),
        a.periodic,
    )
        .hash(&mut h);
    (a.seed, &a.algorithm, a.packing_fraction.to_bits()).hash(&mut h);
    a.target_fraction.map(f64::to_bits).hash(&mut h);
    (a.n_particles, a.n_ranks, &a.packgen_version, &a.scene).hash(&mut h);
    (a.max_overlap.to_bits(), a.overlapping_pairs, &a.stages_run).hash(&mut h);
    a.passing
        .map(|p| (p.mass.map(f64::to_bits), p.number.map(f64::to_bits)))
        .hash(&mut h);
    a.bed.map(|b| b.map(f64::to_bits)).hash(&mut h);
    for stage in &trace.stages {
        (&stage.name, stage.rows.len()).hash(&mut h);
        for r in &stage.rows {
            (
                r.particles,
                r.packing_fraction.to_bits(),
                r.overlapping_pairs,
            )
                .hash(&mut h);
            (r.max_overlap.map(f64::to_bits), r.changed).hash(&mut h);
        }
    }
    if differs(h.finish()) {
        return Err("the ranks passed different file attributes or traces".into());
    }
    Ok(root_seconds(comm, trace))
}

/// The stage times of `trace` by rank 0's clock (each rank measured its
/// own). Collective.
pub(super) fn root_seconds(comm: &dyn Comm, trace: &RunTrace) -> Vec<f64> {
    // Rank 0's value, bit for bit: the others add zero.
    let root = comm.rank() == 0;
    trace
        .stages
        .iter()
        .map(|s| f64::from_bits(comm.sum_u64(if root { s.seconds.to_bits() } else { 0 })))
        .collect()
}

/// Dataset and attribute names for the trace's stages: `/` and `,` become
/// `_`, an empty name becomes `stage`, and a repeated name gets `_2`, `_3`...
pub(super) fn stage_names(trace: &RunTrace) -> Vec<String> {
    let mut names: Vec<String> = Vec::with_capacity(trace.stages.len());
    for stage in &trace.stages {
        let mut base: String = stage
            .name
            .chars()
            .map(|c| if c == '/' || c == ',' { '_' } else { c })
            .collect();
        if base.is_empty() || base == "." || base == ".." {
            base = "stage".into();
        }
        let mut name = base.clone();
        let mut k = 2;
        while names.contains(&name) {
            name = format!("{base}_{k}");
            k += 1;
        }
        names.push(name);
    }
    names
}

/// `/diagnostics/<stage>`: created by every rank, data written by rank 0
/// (the trace is identical everywhere; the others join with empty selections).
pub(super) fn write_diagnostics(
    file: &File,
    xfer: &Transfer,
    layout: &Layout,
    trace: &RunTrace,
    stages: &Stages,
) -> hdf5::Result<()> {
    let group = file.create_group("diagnostics")?;
    str_attr(&group, "stages", &stages.names.join(","))?;
    for (stage, name) in trace.stages.iter().zip(&stages.names) {
        let ds = group
            .new_dataset::<f64>()
            .shape([stage.rows.len(), 6])
            .create(name.as_str())?;
        str_attr(&ds, "columns", DIAGNOSTIC_COLUMNS)?;
        if stage.rows.is_empty() {
            continue;
        }
        let rows: Vec<f64> = if layout.root {
            stage
                .rows
                .iter()
                .flat_map(|r| {
                    [
                        r.elapsed,
                        r.particles as f64,
                        r.packing_fraction,
                        r.overlapping_pairs.map_or(f64::NAN, |n| n as f64),
                        r.max_overlap.unwrap_or(f64::NAN),
                        r.changed as f64,
                    ]
                })
                .collect()
        } else {
            Vec::new()
        };
        xfer.write_rows(&ds, 0, &rows, 6)?;
    }
    Ok(())
}

/// The attributes of d10, d50, d90 (diameters) by mass and by number.
pub const PASSING_MASS: &str = "d10_d50_d90_mass";
pub const PASSING_NUMBER: &str = "d10_d50_d90_number";
/// The attribute of the diameters' mean and standard deviation by number.
pub const DIAMETER_MEAN_SD: &str = "diameter_mean_sd";

pub(super) fn write_attributes(
    file: &File,
    a: &FileAttributes,
    stages: &Stages,
) -> hdf5::Result<()> {
    array_attr(file, "box_lo", &a.box_lo)?;
    array_attr(file, "box_hi", &a.box_hi)?;
    array_attr(file, "periodic", &a.periodic)?;
    scalar_attr(file, "seed", a.seed)?;
    str_attr(file, "algorithm", &a.algorithm)?;
    scalar_attr(file, "packing_fraction", a.packing_fraction)?;
    if let Some(t) = a.target_fraction {
        scalar_attr(file, "target_fraction", t)?;
    }
    scalar_attr(file, "n_particles", a.n_particles)?;
    scalar_attr(file, "n_ranks", a.n_ranks)?;
    str_attr(file, "packgen_version", &a.packgen_version)?;
    str_attr(file, "scene", &a.scene)?;
    scalar_attr(file, "max_overlap", a.max_overlap)?;
    scalar_attr(file, "overlapping_pairs", a.overlapping_pairs)?;
    str_attr(file, "stages_run", &a.stages_run)?;
    if let Some(p) = &a.passing {
        array_attr(file, PASSING_MASS, &p.mass)?;
        array_attr(file, PASSING_NUMBER, &p.number)?;
        array_attr(file, DIAMETER_MEAN_SD, &p.mean_sd)?;
    }
    if let Some([bulk, surface, height]) = a.bed {
        scalar_attr(file, "bed_bulk_fraction", bulk)?;
        scalar_attr(file, "bed_free_surface", surface)?;
        scalar_attr(file, "bed_height", height)?;
    }
    for (name, &seconds) in stages.names.iter().zip(&stages.seconds) {
        scalar_attr(file, &format!("time_{name}"), seconds)?;
    }
    Ok(())
}

pub(super) fn scalar_attr<T: H5Type>(loc: &Location, name: &str, value: T) -> hdf5::Result<()> {
    loc.new_attr::<T>()
        .shape(())
        .create(name)?
        .write_scalar(&value)
}

pub(super) fn array_attr<T: H5Type>(loc: &Location, name: &str, values: &[T]) -> hdf5::Result<()> {
    loc.new_attr::<T>()
        .shape([values.len()])
        .create(name)?
        .write_raw(values)
}

/// A variable-length UTF-8 string attribute (h5py reads it as `str`; its
/// text lives in the global heap, so a long scene has no 64 KiB limit).
pub(super) fn str_attr(loc: &Location, name: &str, value: &str) -> hdf5::Result<()> {
    let value: VarLenUnicode = value
        .parse()
        .map_err(|e| format!("attribute {name}: {e}"))?;
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)?
        .write_scalar(&value)
}
