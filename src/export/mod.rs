//! `packgen export FILE.h5 --format F -o OUT`: a packing file converted to
//! the input of a DEM code or a viewer, streaming.
//!
//! | format   | module     | what it writes |
//! | -------- | ---------- | -------------- |
//! | `lammps` | [`lammps`] | LAMMPS (`atom_style sphere`) / LIGGGHTS (`granular`) data file |
//! | `yade`   | [`yade`]   | `x y z r` lines for YADE's `ymport.text` |
//! | `csv`    | [`csv`]    | `x,y,z,r,id` |
//! | `vtk`    | [`vtk`]    | VTK XML PolyData (`.vtp`), appended raw binary |
//!
//! # Streaming
//!
//! [`PackingReader`] opens the file, checks that packgen wrote it and reads
//! its root attributes; the particle columns are only ever read as
//! hyperslabs of at most `chunk_rows` rows ([`PackingReader::for_each_chunk`],
//! the one loop every format uses), so the memory an export needs is bounded
//! by the chunk, not by the number of particles. A format that needs a column
//! after another (VTK stores each array whole) makes one pass per column.
//!
//! Floats are written with Rust's `{}` for `f64`, the shortest text that
//! reads back to the same value, so every text format round-trips exactly.
//!
//! # Atomic output
//!
//! The output is written as `.<name>.partial` next to `OUT` and renamed into
//! place when complete; on any failure the temporary is removed and nothing
//! appears at `OUT`. Like the main writer, an existing `OUT` is kept unless
//! `--force` is given.

pub mod csv;
pub mod lammps;
pub mod vtk;
pub mod yade;

#[cfg(test)]
mod tests;

use std::cell::Cell;
use std::fmt;
use std::fs;
use std::io::{BufWriter, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::{Dataset, File};

use crate::error::{Error, Result};

/// Rows read per HDF5 call by default (about 40 MB of columns).
pub const DEFAULT_CHUNK_ROWS: usize = 1 << 20;

/// Density written by `--format lammps` when `--density` is not given.
pub const DEFAULT_DENSITY: f64 = 1.0;

/// An export format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Lammps,
    Yade,
    Csv,
    Vtk,
}

impl Format {
    /// The names `--format` accepts, in the order of the help.
    pub const ALLOWED: &'static str = "lammps, yade, csv, vtk";

    /// Parses a `--format` value.
    pub fn parse(text: &str) -> Result<Self> {
        match text.trim().to_ascii_lowercase().as_str() {
            "lammps" | "liggghts" => Ok(Format::Lammps),
            "yade" => Ok(Format::Yade),
            "csv" => Ok(Format::Csv),
            "vtk" | "vtp" => Ok(Format::Vtk),
            other => Err(Error::invalid(
                "format (--format)",
                format!("unknown format '{other}'; allowed: {}", Self::ALLOWED),
            )),
        }
    }
}

impl Format {
    /// Passes the format makes over the file's rows (VTK stores each array whole).
    pub fn passes(self) -> u64 {
        match self {
            Format::Vtk => 3,
            Format::Lammps | Format::Yade | Format::Csv => 1,
        }
    }
}

/// What `packgen export` is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// The packing file (HDF5, as `packgen` writes it).
    pub file: PathBuf,
    pub format: Format,
    /// The output file.
    pub output: PathBuf,
    /// Particle density for `lammps` (the only format that stores one).
    pub density: f64,
    /// Rows per HDF5 read: the bound on the export's memory.
    pub chunk_rows: usize,
    /// Overwrite an existing output.
    pub force: bool,
    /// Draw a progress bar on stderr (see [`crate::progress::visible`]).
    pub show_progress: bool,
}

/// Parses a `--density` value: a positive finite number.
pub fn parse_density(text: &str) -> Result<f64> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(Error::invalid(
            "density (--density)",
            format!("must be a positive finite number, got '{}'", text.trim()),
        )),
    }
}

/// Exports `options.file`; returns the number of particles written.
pub fn export(options: &ExportOptions) -> Result<u64> {
    if options.chunk_rows == 0 {
        return Err(Error::invalid(
            "chunk rows (--chunk-rows)",
            "must be a positive integer",
        ));
    }
    let mut reader = PackingReader::open(&options.file, options.chunk_rows)?;
    crate::scene::check_output(&options.output, options.force)?;
    reader.progress = crate::progress::bar(
        reader.header().n as u64 * options.format.passes(),
        "export",
        "rows",
        options.show_progress,
    );
    let tmp = crate::write::temporary_path(&options.output)?;
    let written = write_to(&reader, options, &tmp).and_then(|()| {
        fs::rename(&tmp, &options.output).map_err(|e| Error::Write {
            path: options.output.clone(),
            message: format!("cannot rename {} into place: {e}", tmp.display()),
        })
    });
    if written.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    if let Some(bar) = &reader.progress {
        // `finish` would fill the bar; a failed export stops where it was.
        if written.is_ok() {
            bar.finish();
        } else {
            bar.abandon();
        }
    }
    written.map(|()| reader.header().n as u64)
}

/// Writes the whole export to `tmp` and syncs it.
fn write_to(reader: &PackingReader, options: &ExportOptions, tmp: &Path) -> Result<()> {
    let file = fs::File::create(tmp).map_err(|e| Error::Output {
        path: options.output.clone(),
        message: format!("cannot create {}: {e}", tmp.display()),
    })?;
    let mut sink = Sink::new(BufWriter::with_capacity(1 << 20, file), &options.output);
    write_format(reader, options, &mut sink)?;
    let file = sink
        .w
        .into_inner()
        .map_err(|e| write_error(&options.output, e.error()))?;
    file.sync_all()
        .map_err(|e| write_error(&options.output, &e))
}

/// Writes `options.format` of `reader` into `sink`.
pub fn write_format<W: Write>(
    reader: &PackingReader,
    options: &ExportOptions,
    sink: &mut Sink<W>,
) -> Result<()> {
    match options.format {
        Format::Lammps => lammps::write(reader, options.density, sink),
        Format::Yade => yade::write(reader, sink),
        Format::Csv => csv::write(reader, sink),
        Format::Vtk => vtk::write(reader, sink),
    }?;
    sink.w.flush().map_err(|e| write_error(&sink.path, &e))
}

fn write_error(path: &Path, e: &std::io::Error) -> Error {
    Error::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A writer that reports its failures as [`Error::Write`] on the output path.
pub struct Sink<W: Write> {
    w: W,
    path: PathBuf,
}

impl<W: Write> Sink<W> {
    /// `w`, whose errors are reported against `path`.
    pub fn new(w: W, path: &Path) -> Self {
        Sink {
            w,
            path: path.to_path_buf(),
        }
    }

    /// Writes formatted text (use with `format_args!`).
    pub fn text(&mut self, args: fmt::Arguments) -> Result<()> {
        self.w
            .write_fmt(args)
            .map_err(|e| write_error(&self.path, &e))
    }

    /// Writes raw bytes.
    pub fn bytes(&mut self, bytes: &[u8]) -> Result<()> {
        self.w
            .write_all(bytes)
            .map_err(|e| write_error(&self.path, &e))
    }

    /// The inner writer.
    pub fn into_inner(self) -> W {
        self.w
    }
}

/// The root attributes of a packing file that the formats use.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// Number of particles (rows of `/particles/*`).
    pub n: usize,
    pub box_lo: [f64; 3],
    pub box_hi: [f64; 3],
    /// Periodic axes (x, y, z).
    pub periodic: [bool; 3],
    pub packing_fraction: f64,
    pub packgen_version: String,
    /// The packing file, as given.
    pub source: PathBuf,
}

impl Header {
    /// The periodic axes as `xy`, or `none`.
    pub fn periodic_axes(&self) -> String {
        let axes: String = "xyz"
            .chars()
            .zip(self.periodic)
            .filter_map(|(c, p)| p.then_some(c))
            .collect();
        if axes.is_empty() {
            "none".into()
        } else {
            axes
        }
    }
}

/// Which columns a pass reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Columns {
    pub position: bool,
    pub radius: bool,
    pub id: bool,
}

impl Columns {
    pub const ALL: Columns = Columns {
        position: true,
        radius: true,
        id: true,
    };
    /// Centres and radii: what the text formats without ids read.
    pub const SPHERES: Columns = Columns {
        position: true,
        radius: true,
        id: false,
    };
}

/// Rows `start..start + len` of the columns a pass asked for (the others empty).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chunk {
    /// Index of the first row in the file.
    pub start: usize,
    /// Number of rows.
    pub len: usize,
    /// `/particles/position`, flattened (x, y, z per row).
    pub position: Vec<f64>,
    pub radius: Vec<f64>,
    pub id: Vec<u64>,
}

impl Chunk {
    /// Row `i`'s centre.
    pub fn point(&self, i: usize) -> [f64; 3] {
        let p = &self.position[3 * i..3 * i + 3];
        [p[0], p[1], p[2]]
    }
}

/// A packing file opened for streaming reads.
pub struct PackingReader {
    header: Header,
    position: Dataset,
    radius: Dataset,
    id: Dataset,
    chunk_rows: usize,
    /// The most rows any single read returned (what bounds the memory).
    largest_read: Cell<usize>,
    /// Advanced by the rows of every chunk.
    progress: Option<indicatif::ProgressBar>,
}

impl PackingReader {
    /// Opens `path`, checks that it is a packing written by packgen and
    /// reads its header. Reads will be at most `chunk_rows` rows.
    pub fn open(path: &Path, chunk_rows: usize) -> Result<Self> {
        let bad = |message: String| Error::Input {
            path: path.to_path_buf(),
            message,
        };
        if path.is_dir() {
            return Err(bad("is a directory, not a packing file".into()));
        }
        if !path.exists() {
            return Err(bad("does not exist".into()));
        }
        let file = File::open(path).map_err(|e| bad(format!("not an HDF5 packing file ({e})")))?;
        let not_ours = |what: String| bad(format!("not a packing file written by packgen: {what}"));
        let version = file
            .attr("packgen_version")
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map_err(|_| not_ours("no packgen_version attribute".into()))?;
        let position = dataset(&file, "particles/position").map_err(&not_ours)?;
        let radius = dataset(&file, "particles/radius").map_err(&not_ours)?;
        let id = dataset(&file, "particles/id").map_err(&not_ours)?;
        let n = match radius.shape().as_slice() {
            [n] => *n,
            s => return Err(not_ours(format!("/particles/radius has shape {s:?}"))),
        };
        if position.shape() != [n, 3] {
            return Err(not_ours(format!(
                "/particles/position has shape {:?}, expected [{n}, 3]",
                position.shape()
            )));
        }
        if id.shape() != [n] {
            return Err(not_ours(format!(
                "/particles/id has shape {:?}, expected [{n}]",
                id.shape()
            )));
        }
        let box_lo = crate::write::read_array::<f64, 3>(&file, "box_lo").map_err(&not_ours)?;
        let box_hi = crate::write::read_array::<f64, 3>(&file, "box_hi").map_err(&not_ours)?;
        if (0..3)
            .any(|a| !(box_lo[a].is_finite() && box_hi[a].is_finite() && box_hi[a] > box_lo[a]))
        {
            return Err(not_ours(format!("degenerate box {box_lo:?} .. {box_hi:?}")));
        }
        let periodic = crate::write::read_array::<u8, 3>(&file, "periodic").map_err(&not_ours)?;
        let packing_fraction = file
            .attr("packing_fraction")
            .and_then(|a| a.read_scalar::<f64>())
            .map_err(|e| not_ours(format!("attribute packing_fraction: {e}")))?;
        Ok(PackingReader {
            header: Header {
                n,
                box_lo,
                box_hi,
                periodic: periodic.map(|p| p != 0),
                packing_fraction,
                packgen_version: version.as_str().to_owned(),
                source: path.to_path_buf(),
            },
            position,
            radius,
            id,
            chunk_rows: chunk_rows.max(1),
            largest_read: Cell::new(0),
            progress: None,
        })
    }

    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The most rows a single read has returned so far.
    pub fn largest_read(&self) -> usize {
        self.largest_read.get()
    }

    /// Reads `rows` of the chosen columns (one hyperslab per column).
    pub fn read(&self, rows: Range<usize>, columns: Columns) -> Result<Chunk> {
        let fail = |what: &str, e: hdf5::Error| Error::Input {
            path: self.header.source.clone(),
            message: format!("reading /particles/{what} rows {rows:?}: {e}"),
        };
        let len = rows.len();
        let mut chunk = Chunk {
            start: rows.start,
            len,
            ..Chunk::default()
        };
        if len == 0 {
            return Ok(chunk);
        }
        if columns.position {
            let a = self
                .position
                .read_slice_2d::<f64, _>((rows.clone(), ..))
                .map_err(|e| fail("position", e))?;
            chunk.position = a.into_raw_vec_and_offset().0;
        }
        if columns.radius {
            let a = self
                .radius
                .read_slice_1d::<f64, _>(rows.clone())
                .map_err(|e| fail("radius", e))?;
            chunk.radius = a.into_raw_vec_and_offset().0;
        }
        if columns.id {
            let a = self
                .id
                .read_slice_1d::<u64, _>(rows.clone())
                .map_err(|e| fail("id", e))?;
            chunk.id = a.into_raw_vec_and_offset().0;
        }
        self.largest_read.set(self.largest_read.get().max(len));
        Ok(chunk)
    }

    /// The streaming loop: calls `f` on consecutive chunks of at most
    /// `chunk_rows` rows, in file order, until the file ends or `f` fails.
    pub fn for_each_chunk(
        &self,
        columns: Columns,
        mut f: impl FnMut(&Chunk) -> Result<()>,
    ) -> Result<()> {
        let n = self.header.n;
        let mut start = 0;
        while start < n {
            let end = n.min(start + self.chunk_rows);
            f(&self.read(start..end, columns)?)?;
            if let Some(bar) = &self.progress {
                bar.inc((end - start) as u64);
            }
            start = end;
        }
        Ok(())
    }
}

fn dataset(file: &File, name: &str) -> std::result::Result<Dataset, String> {
    file.dataset(name)
        .map_err(|_| format!("no /{name} dataset"))
}
