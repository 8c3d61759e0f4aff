//! Row-block transfers into an HDF5 dataset: the only raw HDF5 calls in
//! packgen.
//!
//! Why raw FFI: hdf5-metno 0.15's `Writer::write_slice` always passes
//! `H5P_DEFAULT` as the dataset-transfer property list (independent MPI-IO)
//! and returns early, without calling `H5Dwrite`, when the selection is
//! empty. Collective MPI-IO needs the opposite on both counts: a transfer
//! list with `H5FD_MPIO_COLLECTIVE`, and every rank calling `H5Dwrite` the
//! same number of times, a rank with nothing to write joining with an empty
//! (`H5Sselect_none`) selection. So this module creates that transfer list
//! and calls `H5Dwrite` on a hyperslab itself. Everything else (files,
//! groups, datasets, attributes, datatypes) goes through the safe crate.
//!
//! Every call runs under hdf5-metno's global library lock
//! ([`hdf5::sync::sync`]), as the crate's own calls do.

use hdf5::{Dataset, Datatype, H5Type};
use hdf5_sys::h5::{herr_t, hsize_t};
use hdf5_sys::h5d::{H5Dget_space, H5Dwrite};
use hdf5_sys::h5i::hid_t;
use hdf5_sys::h5p::H5P_DEFAULT;
use hdf5_sys::h5s::{
    H5S_seloper_t, H5Sclose, H5Screate_simple, H5Sget_simple_extent_dims,
    H5Sget_simple_extent_ndims, H5Sselect_hyperslab, H5Sselect_none,
};

/// An owned HDF5 identifier closed by `close` on drop.
struct Owned {
    id: hid_t,
    close: unsafe extern "C" fn(hid_t) -> herr_t,
}

impl Drop for Owned {
    fn drop(&mut self) {
        hdf5::sync::sync(|| unsafe {
            (self.close)(self.id);
        });
    }
}

/// Turns a negative HDF5 return into the library's error (its error stack).
fn check<T: Copy + PartialOrd + Default>(value: T, what: &str) -> hdf5::Result<T> {
    if value < T::default() {
        // The message comes off HDF5's error stack, as in hdf5-metno's own calls.
        match hdf5::Error::query() {
            Ok(err) | Err(err) => Err(format!("{what}: {err}").into()),
        }
    } else {
        Ok(value)
    }
}

/// A dataset-transfer property list: collective MPI-IO when the file is
/// shared by several processes, the library default otherwise.
pub(super) struct Transfer {
    plist: Option<Owned>,
}

impl Transfer {
    /// A transfer list; `collective` requires a file opened with the MPI-IO
    /// driver (and the `mpi` feature).
    pub(super) fn new(collective: bool) -> hdf5::Result<Transfer> {
        if !collective {
            return Ok(Transfer { plist: None });
        }
        Self::collective()
    }

    #[cfg(feature = "mpi")]
    fn collective() -> hdf5::Result<Transfer> {
        use hdf5_sys::h5p::{H5FD_mpio_xfer_t, H5Pclose, H5Pcreate, H5Pset_dxpl_mpio};
        hdf5::sync::sync(|| unsafe {
            let id = check(
                H5Pcreate(*hdf5::globals::H5P_DATASET_XFER),
                "H5Pcreate(dxpl)",
            )?;
            let plist = Owned {
                id,
                close: H5Pclose,
            };
            check(
                H5Pset_dxpl_mpio(plist.id, H5FD_mpio_xfer_t::H5FD_MPIO_COLLECTIVE),
                "H5Pset_dxpl_mpio",
            )?;
            Ok(Transfer { plist: Some(plist) })
        })
    }

    #[cfg(not(feature = "mpi"))]
    fn collective() -> hdf5::Result<Transfer> {
        Err("collective HDF5 transfers need packgen built with the `mpi` feature".into())
    }

    fn id(&self) -> hid_t {
        self.plist.as_ref().map_or(H5P_DEFAULT, |p| p.id)
    }

    /// Writes `data`, laid out as `data.len() / row_len` rows of `row_len`
    /// elements, into rows `first_row..` of the 1-D or 2-D dataset `ds`
    /// (`row_len` is 1 for a 1-D dataset and the column count for a 2-D one).
    ///
    /// Always calls `H5Dwrite`, also for an empty `data` (an empty selection
    /// in file and memory), so that under collective transfer every rank can
    /// join every call.
    pub(super) fn write_rows<T: H5Type>(
        &self,
        ds: &Dataset,
        first_row: u64,
        data: &[T],
        row_len: usize,
    ) -> hdf5::Result<()> {
        assert!(
            row_len > 0 && data.len().is_multiple_of(row_len),
            "ragged row block"
        );
        let rows = (data.len() / row_len) as hsize_t;
        let mem_type = Datatype::from_type::<T>()?;
        hdf5::sync::sync(|| unsafe {
            let fspace = Owned {
                id: check(H5Dget_space(ds.id()), "H5Dget_space")?,
                close: H5Sclose,
            };
            let ndim = check(
                H5Sget_simple_extent_ndims(fspace.id),
                "H5Sget_simple_extent_ndims",
            )?;
            let ndim = ndim as usize;
            if !(1..=2).contains(&ndim) {
                return Err(format!("expected a 1-D or 2-D dataset, got {ndim}-D").into());
            }
            let mut dims: [hsize_t; 2] = [0; 2];
            check(
                H5Sget_simple_extent_dims(fspace.id, dims.as_mut_ptr(), std::ptr::null_mut()),
                "H5Sget_simple_extent_dims",
            )?;
            let cols = if ndim == 2 { dims[1] } else { 1 };
            if cols != row_len as hsize_t {
                return Err(
                    format!("row length {row_len} does not match the dataset's {cols}").into(),
                );
            }
            if first_row.checked_add(rows).is_none_or(|end| end > dims[0]) {
                return Err(format!(
                    "rows {first_row}..{} outside the dataset's {} rows",
                    first_row.saturating_add(rows),
                    dims[0]
                )
                .into());
            }
            // Memory space: the block as it lies in `data`; never zero-sized
            // (an empty block gets a one-row space with nothing selected).
            let mem_dims: [hsize_t; 2] = [rows.max(1), row_len as hsize_t];
            let mspace = Owned {
                id: check(
                    H5Screate_simple(ndim as i32, mem_dims.as_ptr(), std::ptr::null()),
                    "H5Screate_simple",
                )?,
                close: H5Sclose,
            };
            if rows == 0 {
                check(H5Sselect_none(fspace.id), "H5Sselect_none(file)")?;
                check(H5Sselect_none(mspace.id), "H5Sselect_none(memory)")?;
            } else {
                let start: [hsize_t; 2] = [first_row, 0];
                let count: [hsize_t; 2] = [rows, cols];
                check(
                    H5Sselect_hyperslab(
                        fspace.id,
                        H5S_seloper_t::H5S_SELECT_SET,
                        start.as_ptr(),
                        std::ptr::null(),
                        count.as_ptr(),
                        std::ptr::null(),
                    ),
                    "H5Sselect_hyperslab",
                )?;
            }
            // An empty slice's pointer is dangling but non-null; HDF5 reads
            // nothing through it when nothing is selected.
            check(
                H5Dwrite(
                    ds.id(),
                    mem_type.id(),
                    mspace.id,
                    fspace.id,
                    self.id(),
                    data.as_ptr().cast(),
                ),
                "H5Dwrite",
            )?;
            Ok(())
        })
    }
}
