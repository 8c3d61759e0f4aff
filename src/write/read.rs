//! Reading a packing file back (one process, serial HDF5): for tests and for
//! reports on finished runs.

use std::path::Path;

use hdf5::types::VarLenUnicode;
use hdf5::{File, H5Type, Location};

use super::DIAGNOSTIC_COLUMNS;
use crate::error::{Error, Result};

/// The contents of a packing file, as [`super::write_packing`] writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct PackingFile {
    /// `/particles/position`, in file (canonical) order.
    pub position: Vec<[f64; 3]>,
    /// `/particles/radius`.
    pub radius: Vec<f64>,
    /// `/particles/id`.
    pub id: Vec<u64>,
    pub box_lo: [f64; 3],
    pub box_hi: [f64; 3],
    pub periodic: [u8; 3],
    pub packing_fraction: f64,
    pub n_ranks: u64,
    pub seed: u64,
    /// The resolved scene, TOML text.
    pub scene: String,
    pub algorithm: String,
    pub target_fraction: Option<f64>,
    /// d10, d50, d90 by mass and by number (absent for one radius and in
    /// files from before they were written).
    pub passing: Option<crate::psd::passing::Passing>,
    /// A settled bed's bulk fraction (NaN: none), free surface and height
    /// (`--gravity`).
    pub bed: Option<[f64; 3]>,
    /// `/diagnostics/<stage>` in stage order: rows of
    /// (elapsed, particles, packing_fraction, overlapping_pairs, max_overlap, changed).
    pub diagnostics: Vec<(String, Vec<[f64; 6]>)>,
}

/// Reads the packing file at `path`.
pub fn read_packing(path: &Path) -> Result<PackingFile> {
    read(path).map_err(|message| Error::Output {
        path: path.to_path_buf(),
        message: format!("not a readable packing file: {message}"),
    })
}

fn read(path: &Path) -> std::result::Result<PackingFile, String> {
    let file = File::open(path).map_err(|e| e.to_string())?;

    let n = dataset_len(&file, "particles/radius")?;
    let flat: Vec<f64> = read_dataset(&file, "particles/position", &[n, 3])?;
    let position = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let radius = read_dataset(&file, "particles/radius", &[n])?;
    let id = read_dataset(&file, "particles/id", &[n])?;

    let target_fraction = if has_attr(&file, "target_fraction")? {
        Some(scalar(&file, "target_fraction")?)
    } else {
        None
    };

    let passing = if has_attr(&file, super::PASSING_MASS)? {
        Some(crate::psd::passing::Passing {
            mass: array(&file, super::PASSING_MASS)?,
            number: array(&file, super::PASSING_NUMBER)?,
            // Files from before it was written have none.
            mean_sd: if has_attr(&file, super::DIAMETER_MEAN_SD)? {
                array(&file, super::DIAMETER_MEAN_SD)?
            } else {
                [f64::NAN; 2]
            },
        })
    } else {
        None
    };

    let bed = if has_attr(&file, "bed_bulk_fraction")? {
        Some([
            scalar(&file, "bed_bulk_fraction")?,
            scalar(&file, "bed_free_surface")?,
            scalar(&file, "bed_height")?,
        ])
    } else {
        None
    };

    Ok(PackingFile {
        position,
        radius,
        id,
        box_lo: array(&file, "box_lo")?,
        box_hi: array(&file, "box_hi")?,
        periodic: array(&file, "periodic")?,
        packing_fraction: scalar(&file, "packing_fraction")?,
        n_ranks: scalar(&file, "n_ranks")?,
        seed: scalar(&file, "seed")?,
        scene: string(&file, "scene")?,
        algorithm: string(&file, "algorithm")?,
        target_fraction,
        passing,
        bed,
        diagnostics: diagnostics(&file)?,
    })
}

fn dataset_len(file: &File, name: &str) -> std::result::Result<usize, String> {
    let ds = file.dataset(name).map_err(|e| format!("/{name}: {e}"))?;
    match ds.shape().as_slice() {
        [n] => Ok(*n),
        shape => Err(format!(
            "/{name}: expected one dimension, found shape {shape:?}"
        )),
    }
}

/// Reads a whole dataset after checking its shape.
fn read_dataset<T: H5Type>(
    file: &File,
    name: &str,
    shape: &[usize],
) -> std::result::Result<Vec<T>, String> {
    let ds = file.dataset(name).map_err(|e| format!("/{name}: {e}"))?;
    if ds.shape() != shape {
        return Err(format!(
            "/{name}: expected shape {shape:?}, found {:?}",
            ds.shape()
        ));
    }
    if shape.iter().product::<usize>() == 0 {
        return Ok(Vec::new());
    }
    ds.read_raw::<T>().map_err(|e| format!("/{name}: {e}"))
}

fn has_attr(loc: &Location, name: &str) -> std::result::Result<bool, String> {
    Ok(loc
        .attr_names()
        .map_err(|e| e.to_string())?
        .iter()
        .any(|a| a == name))
}

fn scalar<T: H5Type>(loc: &Location, name: &str) -> std::result::Result<T, String> {
    loc.attr(name)
        .and_then(|a| a.read_scalar::<T>())
        .map_err(|e| format!("attribute {name}: {e}"))
}

/// An attribute of `N` values, e.g. a 3-vector (also read by `packgen export`).
pub(crate) fn array<T: H5Type + Copy, const N: usize>(
    loc: &Location,
    name: &str,
) -> std::result::Result<[T; N], String> {
    let values: Vec<T> = loc
        .attr(name)
        .and_then(|a| a.read_raw::<T>())
        .map_err(|e| format!("attribute {name}: {e}"))?;
    <[T; N]>::try_from(values.as_slice()).map_err(|_| {
        format!(
            "attribute {name}: expected {N} values, found {}",
            values.len()
        )
    })
}

fn string(loc: &Location, name: &str) -> std::result::Result<String, String> {
    scalar::<VarLenUnicode>(loc, name).map(|s| s.as_str().to_owned())
}

/// Stage name and rows, as in [`PackingFile::diagnostics`].
type StageRows = (String, Vec<[f64; 6]>);

/// `/diagnostics/*`, in the order of the group's `stages` attribute.
pub(super) fn diagnostics(file: &File) -> std::result::Result<Vec<StageRows>, String> {
    let group = file
        .group("diagnostics")
        .map_err(|e| format!("/diagnostics: {e}"))?;
    let order = string(&group, "stages")?;
    let names: Vec<&str> = order.split(',').filter(|s| !s.is_empty()).collect();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let path = format!("diagnostics/{name}");
        let ds = file.dataset(&path).map_err(|e| format!("/{path}: {e}"))?;
        let shape = ds.shape();
        if shape.len() != 2 || shape[1] != 6 {
            return Err(format!(
                "/{path}: expected shape (rows, 6), found {shape:?}"
            ));
        }
        let columns = string(&ds, "columns")?;
        if columns != DIAGNOSTIC_COLUMNS {
            return Err(format!("/{path}: unexpected columns {columns:?}"));
        }
        let flat: Vec<f64> = read_dataset(file, &path, &[shape[0], 6])?;
        let rows = flat
            .chunks_exact(6)
            .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
            .collect();
        out.push((name.to_owned(), rows));
    }
    Ok(out)
}
