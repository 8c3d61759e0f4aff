//! `packgen report FILE.h5`: a text summary of a finished packing file and
//! four plots next to it (or in `--out-dir`), drawn with `plotters` (see
//! [`plot`]), each as SVG and as PNG (`<stem>.<plot>.png`, the same drawing
//! at 840 x 470 pixels):
//!
//! - `<stem>.overlap.svg`: largest overlap (log scale) against wall time, one
//!   line per stage that recorded any overlap;
//! - `<stem>.fraction.svg`: packing fraction against wall time, one line per
//!   stage (time is cumulative over the stages, in run order);
//! - `<stem>.profile.svg`: the solid fraction of slabs across the box along
//!   x, y and z, which shows the layering at walls;
//! - `<stem>.psd.svg`: the sieve curve of the file's spheres (cumulative
//!   percent of the mass passing against diameter, log diameter axis), with
//!   the scene's sieve table as a dashed line when the run drew from one.

pub mod plot;
mod profile;
mod sieve;

use std::fmt::Write;
use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;

use crate::error::{Error, Result};
use crate::write::{read_packing, PackingFile};
use plot::{Plot, Series, GREY};
pub use profile::{slab_profile, sphere_slice_volume};

/// Slabs per axis of the profile.
pub const PROFILE_SLABS: usize = 50;
/// Rows printed per stage table (evenly spaced), plus the last row.
pub const TABLE_ROWS: usize = 30;

/// What `packgen report` is asked to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportOptions {
    /// The packing file (HDF5, as `packgen` writes it).
    pub file: PathBuf,
    /// Where the plots go (created if missing); by default the file's directory.
    pub out_dir: Option<PathBuf>,
}

/// Reads `options.file`, writes the plots and returns the text report (what
/// `packgen report` prints). A file that is missing or not a packgen file is
/// an [`Error::Output`] on the file; an unusable output directory an
/// [`Error::Output`] on the directory; a failed plot write an [`Error::Write`].
pub fn report(options: &ReportOptions) -> Result<String> {
    let path = &options.file;
    let file = read_packing(path)?;
    let bad = |message: String| Error::Output {
        path: path.clone(),
        message: format!("not a usable packing file: {message}"),
    };
    if file
        .box_lo
        .iter()
        .zip(&file.box_hi)
        .any(|(l, h)| !(l.is_finite() && h.is_finite() && h > l))
    {
        return Err(bad(format!(
            "degenerate box {:?} .. {:?}",
            file.box_lo, file.box_hi
        )));
    }
    let extra = read_extras(path).map_err(bad)?;
    let stages = stage_times(&file, &extra);

    let dir = match &options.out_dir {
        Some(d) => d.clone(),
        None => match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        },
    };
    std::fs::create_dir_all(&dir).map_err(|e| Error::Output {
        path: dir.clone(),
        message: format!("cannot create the report directory: {e}"),
    })?;
    let stem = path
        .file_stem()
        .map_or("packing".into(), |s| s.to_string_lossy().into_owned());

    let periodic = file.periodic.map(|p| p != 0);
    let profile = slab_profile(
        &file.position,
        &file.radius,
        file.box_lo,
        file.box_hi,
        periodic,
        PROFILE_SLABS,
    );

    let mut out = String::new();
    summary(&mut out, path, &file, &extra, &stages);
    for ((name, rows), stage) in file.diagnostics.iter().zip(&stages) {
        stage_table(&mut out, name, rows, stage.seconds);
    }
    profile_table(&mut out, &file, &profile);

    let plots = [
        ("overlap", overlap_plot(&file, &stages)),
        ("fraction", fraction_plot(&file, &stages)),
        ("profile", profile_plot(&file, &profile)),
        ("psd", sieve::sieve_plot(&file)),
    ];
    let _ = writeln!(out, "\nplots");
    for (kind, plot) in plots {
        let target = dir.join(format!("{stem}.{kind}.svg"));
        let write_error = |message: String| Error::Write {
            path: target.clone(),
            message,
        };
        let svg = plot::render(&plot).map_err(write_error)?;
        std::fs::write(&target, svg).map_err(|e| write_error(e.to_string()))?;
        let png = target.with_extension("png");
        plot::render_png(&plot, &png).map_err(|message| Error::Write {
            path: png.clone(),
            message,
        })?;
        let _ = writeln!(out, "  {kind:<9} {}", target.display());
        let _ = writeln!(out, "  {:<9} {}", "", png.display());
    }
    Ok(out)
}

/// Root attributes that [`PackingFile`] does not carry; each optional.
#[derive(Debug, Default)]
struct Extras {
    n_particles: Option<u64>,
    max_overlap: Option<f64>,
    overlapping_pairs: Option<u64>,
    stages_run: Option<String>,
    version: Option<String>,
    /// `time_<stage>` attributes, by stage name.
    times: Vec<(String, f64)>,
}

fn read_extras(path: &Path) -> std::result::Result<Extras, String> {
    let file = hdf5::File::open(path).map_err(|e| e.to_string())?;
    let names = file.attr_names().map_err(|e| e.to_string())?;
    let has = |n: &str| names.iter().any(|a| a == n);
    let f64_of = |n: &str| {
        has(n)
            .then(|| file.attr(n).and_then(|a| a.read_scalar::<f64>()).ok())
            .flatten()
    };
    let u64_of = |n: &str| {
        has(n)
            .then(|| file.attr(n).and_then(|a| a.read_scalar::<u64>()).ok())
            .flatten()
    };
    let str_of = |n: &str| {
        has(n)
            .then(|| {
                file.attr(n)
                    .and_then(|a| a.read_scalar::<VarLenUnicode>())
                    .ok()
            })
            .flatten()
            .map(|s| s.as_str().to_owned())
    };
    let times = names
        .iter()
        .filter_map(|n| Some((n.strip_prefix("time_")?.to_owned(), f64_of(n)?)))
        .collect();
    Ok(Extras {
        n_particles: u64_of("n_particles"),
        max_overlap: f64_of("max_overlap"),
        overlapping_pairs: u64_of("overlapping_pairs"),
        stages_run: str_of("stages_run"),
        version: str_of("packgen_version"),
        times,
    })
}

/// Wall time of one stage and when it started within the run.
#[derive(Debug, Clone, Copy)]
struct StageTime {
    /// Seconds from the run's first stage start to this stage's start.
    start: f64,
    /// The stage's wall time: its `time_<stage>` attribute, else its last row.
    seconds: f64,
}

fn stage_times(file: &PackingFile, extra: &Extras) -> Vec<StageTime> {
    let mut start = 0.0;
    file.diagnostics
        .iter()
        .map(|(name, rows)| {
            let recorded = extra.times.iter().find(|(n, _)| n == name).map(|t| t.1);
            let last = rows.last().map_or(0.0, |r| r[0]);
            let seconds = recorded
                .filter(|s| s.is_finite() && *s >= 0.0)
                .unwrap_or(if last.is_finite() { last } else { 0.0 });
            let t = StageTime { start, seconds };
            start += seconds;
            t
        })
        .collect()
}

/// `n thing` or `n things`.
fn plural(n: usize, thing: &str) -> String {
    if n == 1 {
        format!("1 {thing}")
    } else {
        format!("{n} {thing}s")
    }
}

/// A small positive number in scientific notation, and 0 as `0`.
fn sci(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else {
        format!("{v:.3e}")
    }
}

fn axes_text(periodic: [u8; 3]) -> String {
    let axes: Vec<&str> = ["x", "y", "z"]
        .into_iter()
        .zip(periodic)
        .filter(|(_, p)| *p != 0)
        .map(|(a, _)| a)
        .collect();
    if axes.is_empty() {
        "none (walls on every axis)".into()
    } else {
        axes.join(", ")
    }
}

fn summary(out: &mut String, path: &Path, f: &PackingFile, x: &Extras, stages: &[StageTime]) {
    let len: Vec<f64> = (0..3).map(|a| f.box_hi[a] - f.box_lo[a]).collect();
    let _ = writeln!(out, "packing file       {}", path.display());
    if let Some(v) = &x.version {
        let _ = writeln!(out, "written by         packgen {v}");
    }
    let _ = writeln!(out, "particles          {}", f.radius.len());
    if let Some(n) = x.n_particles.filter(|&n| n != f.radius.len() as u64) {
        let _ = writeln!(out, "  (attribute n_particles says {n})");
    }
    let _ = writeln!(out, "packing fraction   {:.6}", f.packing_fraction);
    if let Some(t) = f.target_fraction {
        let _ = writeln!(out, "target fraction    {t}");
    }
    if !f.radius.is_empty() {
        let (lo, hi) = f
            .radius
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| {
                (a.min(r), b.max(r))
            });
        let mean = f.radius.iter().sum::<f64>() / f.radius.len() as f64;
        if lo == hi {
            let _ = writeln!(out, "radius             {lo}");
        } else {
            let _ = writeln!(
                out,
                "radius             {lo:.6} .. {hi:.6} (mean {mean:.6})"
            );
            if let Some(p) = crate::psd::passing::summary_passing(&f.radius, &crate::comm::Local) {
                out.push_str(&crate::psd::passing::passing_text(&p, ""));
            }
        }
    }
    let _ = writeln!(
        out,
        "box                [{}, {}, {}] .. [{}, {}, {}] (size {} x {} x {})",
        f.box_lo[0],
        f.box_lo[1],
        f.box_lo[2],
        f.box_hi[0],
        f.box_hi[1],
        f.box_hi[2],
        len[0],
        len[1],
        len[2]
    );
    let _ = writeln!(out, "periodic axes      {}", axes_text(f.periodic));
    let _ = writeln!(out, "algorithm          {}", f.algorithm);
    let _ = writeln!(out, "seed               {}", f.seed);
    let _ = writeln!(out, "ranks              {}", f.n_ranks);
    if let Some(m) = x.max_overlap {
        let _ = writeln!(out, "max overlap        {} (of the smaller radius)", sci(m));
    }
    if let Some(p) = x.overlapping_pairs {
        let _ = writeln!(out, "overlapping pairs  {p}");
    }
    if let Some(s) = &x.stages_run {
        let _ = writeln!(out, "stages run         {s}");
    }
    if !stages.is_empty() {
        let _ = writeln!(out, "stage times");
        for ((name, rows), t) in f.diagnostics.iter().zip(stages) {
            let _ = writeln!(
                out,
                "  {name:<16} {:>10.4} s  ({})",
                t.seconds,
                plural(rows.len(), "row")
            );
        }
        let total: f64 = stages.iter().map(|t| t.seconds).sum();
        let _ = writeln!(out, "  {:<16} {total:>10.4} s", "total");
    }
}

/// Row indices to print: all of them, or [`TABLE_ROWS`] evenly spaced plus the last.
fn sampled_rows(n: usize) -> Vec<usize> {
    if n <= TABLE_ROWS + 1 {
        return (0..n).collect();
    }
    let mut v: Vec<usize> = (0..TABLE_ROWS).map(|j| j * (n - 1) / TABLE_ROWS).collect();
    v.push(n - 1);
    v.dedup();
    v
}

fn stage_table(out: &mut String, name: &str, rows: &[[f64; 6]], seconds: f64) {
    let shown = sampled_rows(rows.len());
    let _ = write!(
        out,
        "\nstage {name}: {}, {seconds:.4} s",
        plural(rows.len(), "row")
    );
    if rows.is_empty() {
        let _ = writeln!(out);
        return;
    }
    if shown.len() < rows.len() {
        let _ = write!(
            out,
            " (showing {} evenly spaced rows and the last)",
            shown.len() - 1
        );
    }
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "  {:>10} {:>12} {:>9} {:>13} {:>11} {:>10}",
        "elapsed_s", "particles", "fraction", "overlap_pairs", "max_overlap", "changed"
    );
    let count = |v: f64| {
        if v.is_finite() {
            format!("{v:.0}")
        } else {
            format!("{v}")
        }
    };
    for &i in &shown {
        let r = rows[i];
        let _ = writeln!(
            out,
            "  {:>10.4} {:>12} {:>9.6} {:>13} {:>11} {:>10}",
            r[0],
            count(r[1]),
            r[2],
            count(r[3]),
            sci(r[4]),
            count(r[5])
        );
    }
}

fn profile_table(out: &mut String, f: &PackingFile, profile: &[Vec<f64>; 3]) {
    let _ = writeln!(
        out,
        "\nslab profile ({PROFILE_SLABS} slabs per axis; solid fraction of each slab)"
    );
    let _ = writeln!(
        out,
        "  {:<4} {:<8} {:>10} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "axis", "faces", "slab", "mean", "min", "max", "first", "last"
    );
    for (a, v) in profile.iter().enumerate() {
        let width = (f.box_hi[a] - f.box_lo[a]) / PROFILE_SLABS as f64;
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let faces = if f.periodic[a] != 0 {
            "periodic"
        } else {
            "walls"
        };
        let _ = writeln!(
            out,
            "  {:<4} {faces:<8} {width:>10.4} {mean:>9.6} {min:>9.6} {max:>9.6} {:>9.6} {:>9.6}",
            ["x", "y", "z"][a],
            v[0],
            v[v.len() - 1]
        );
    }
}

/// Starts of the stages with rows as marks on a time axis (none for a single stage).
fn stage_marks(f: &PackingFile, stages: &[StageTime]) -> Vec<(f64, String)> {
    let marks: Vec<(f64, String)> = f
        .diagnostics
        .iter()
        .zip(stages)
        .filter(|((_, rows), _)| !rows.is_empty())
        .map(|((n, _), t)| (t.start, n.clone()))
        .collect();
    if marks.len() < 2 {
        return Vec::new();
    }
    marks
}

/// One series per stage of column `col` against cumulative time, for stages `keep` accepts.
fn time_series(
    f: &PackingFile,
    stages: &[StageTime],
    col: usize,
    keep: impl Fn(&[[f64; 6]]) -> bool,
) -> Vec<Series> {
    f.diagnostics
        .iter()
        .zip(stages)
        .filter(|((_, rows), _)| keep(rows))
        .map(|((name, rows), t)| Series {
            label: name.clone(),
            points: rows.iter().map(|r| [t.start + r[0], r[col]]).collect(),
            ..Default::default()
        })
        .collect()
}

fn total_time(stages: &[StageTime]) -> f64 {
    stages.last().map_or(0.0, |t| t.start + t.seconds)
}

/// The time axis: the whole run and a little room after its end.
fn time_range(stages: &[StageTime]) -> Option<(f64, f64)> {
    Some((0.0, 1.02 * total_time(stages)))
}

fn overlap_plot(f: &PackingFile, stages: &[StageTime]) -> Plot {
    let overlapping = |rows: &[[f64; 6]]| rows.iter().any(|r| r[4].is_finite() && r[4] > 0.0);
    Plot {
        title: "Largest overlap against wall time".into(),
        x_label: "wall time since the first stage started [s]".into(),
        y_label: "max overlap / smaller radius".into(),
        log_y: true,
        x_range: time_range(stages),
        series: time_series(f, stages, 4, overlapping),
        marks: stage_marks(f, stages),
        empty_note: "no stage recorded a non-zero overlap".into(),
        ..Default::default()
    }
}

fn fraction_plot(f: &PackingFile, stages: &[StageTime]) -> Plot {
    let mut series = time_series(f, stages, 2, |rows| !rows.is_empty());
    if let Some(t) = f.target_fraction {
        let end = total_time(stages);
        series.push(Series {
            label: format!("target {t}"),
            points: vec![[0.0, t], [end, t]],
            dashed: true,
            color: Some(GREY),
        });
    }
    Plot {
        title: "Packing fraction against wall time".into(),
        x_label: "wall time since the first stage started [s]".into(),
        y_label: "packing fraction".into(),
        x_range: time_range(stages),
        series,
        marks: stage_marks(f, stages),
        empty_note: "no stage recorded any rows".into(),
        ..Default::default()
    }
}

fn profile_plot(f: &PackingFile, profile: &[Vec<f64>; 3]) -> Plot {
    let mut series: Vec<Series> = profile
        .iter()
        .enumerate()
        .map(|(a, v)| {
            let width = (f.box_hi[a] - f.box_lo[a]) / v.len() as f64;
            let faces = if f.periodic[a] != 0 {
                "periodic"
            } else {
                "walls"
            };
            Series {
                label: format!("{} ({faces})", ["x", "y", "z"][a]),
                points: v
                    .iter()
                    .enumerate()
                    .map(|(k, &y)| [(k as f64 + 0.5) * width, y])
                    .collect(),
                ..Default::default()
            }
        })
        .collect();
    let longest = (0..3)
        .map(|a| f.box_hi[a] - f.box_lo[a])
        .fold(0.0, f64::max);
    series.push(Series {
        label: format!("whole box {:.4}", f.packing_fraction),
        points: vec![[0.0, f.packing_fraction], [longest, f.packing_fraction]],
        dashed: true,
        color: Some(GREY),
    });
    Plot {
        title: format!("Solid fraction of {PROFILE_SLABS} slabs along each axis"),
        x_label: "distance from the lower box face (slab centre)".into(),
        y_label: "slab solid fraction".into(),
        x_range: Some((0.0, longest)),
        series,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests;
