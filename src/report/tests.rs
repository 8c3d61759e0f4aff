//! Tests of the `report` module.

use super::*;
use crate::comm::Local;
use crate::trace::{RunTrace, StageTrace, TraceRow};
use crate::write::{write_packing, FileAttributes, LocalParticles, RadiusColumn};
use std::f64::consts::PI;

fn attrs(n: u64, fraction: f64) -> FileAttributes {
    FileAttributes {
        box_lo: [0.0, 0.0, 0.0],
        box_hi: [4.0, 4.0, 4.0],
        periodic: [1, 0, 0],
        seed: 7,
        algorithm: "alg2".into(),
        packing_fraction: fraction,
        target_fraction: None,
        n_particles: n,
        n_ranks: 1,
        packgen_version: "0.1.0".into(),
        scene: "[box]\n".into(),
        max_overlap: 0.0,
        overlapping_pairs: 0,
        stages_run: "insert,delete,relax".into(),
        passing: None,
        bed: None,
    }
}

/// A run of plausible shape: insert, delete (overlaps fall), relax
/// (2000 iterations, overlap decays exponentially), refill (no
/// overlaps), and a stage without rows.
fn trace() -> RunTrace {
    let row = |t: f64, n: u64, phi: f64, pairs: u64, overlap: f64| TraceRow {
        elapsed: t,
        particles: n,
        packing_fraction: phi,
        overlapping_pairs: Some(pairs),
        max_overlap: Some(overlap),
        changed: pairs / 3,
    };
    let relax = |i: u64| {
        let x = i as f64;
        row(
            0.01 * x,
            110,
            0.55 + 0.05 * (1.0 - (-x / 400.0).exp()),
            2000 / (i + 1),
            0.05 * (-x / 150.0).exp(),
        )
    };
    let stage = |name: &str, seconds: f64, rows: Vec<TraceRow>| StageTrace {
        name: name.into(),
        seconds,
        rows,
    };
    RunTrace {
        stages: vec![
            stage("insert", 0.25, vec![row(0.25, 200, 0.9, 900, 0.9)]),
            stage(
                "delete",
                0.5,
                (0..10)
                    .map(|i| {
                        row(
                            0.05 * (i + 1) as f64,
                            200 - 9 * i,
                            0.9 - 0.035 * i as f64,
                            900 / (i + 1) / (i + 1),
                            0.9 * 0.7f64.powi(i as i32),
                        )
                    })
                    .collect(),
            ),
            stage("relax", 20.0, (0..2000).map(relax).collect()),
            stage(
                "refill",
                0.125,
                (0..3)
                    .map(|i| {
                        row(
                            0.04 * (i + 1) as f64,
                            111 + i,
                            0.6 + 0.001 * i as f64,
                            0,
                            0.0,
                        )
                    })
                    .collect(),
            ),
            stage("empty", 0.0, vec![]),
        ],
    }
}

fn write_one_sphere(path: &Path) -> f64 {
    let r = 1.0;
    let fraction = 4.0 / 3.0 * PI / 64.0;
    let p = LocalParticles {
        position: &[[2.0, 2.0, 2.0]],
        radius: RadiusColumn::Uniform(r),
        id: &[0],
    };
    write_packing(path, &Local, &p, &attrs(1, fraction), &trace(), &[]).unwrap();
    fraction
}

/// A PNG's pixels as RGB rows, after checking its signature and that its
/// IHDR chunk (the first) gives [`plot::SIZE`].
fn read_png(path: &Path) -> (usize, Vec<[u8; 3]>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: signature",
        path.display()
    );
    assert_eq!(
        &bytes[8..16],
        b"\0\0\0\x0dIHDR",
        "{}: IHDR first",
        path.display()
    );
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    assert_eq!(
        (be(16), be(20)),
        plot::SIZE,
        "{}: IHDR size",
        path.display()
    );
    let mut decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), plot::SIZE);
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{}: {:?}", path.display(), info.color_type);
    let pixels = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width as usize, pixels)
}

#[test]
fn report_writes_png_plots_that_decode_and_are_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pack.h5");
    write_one_sphere(&path);
    let text = report(&ReportOptions {
        file: path,
        out_dir: None,
    })
    .unwrap();
    for kind in ["overlap", "fraction", "profile", "psd"] {
        let png = dir.path().join(format!("pack.{kind}.png"));
        assert!(
            text.contains(&png.display().to_string()),
            "{kind}: not listed"
        );
        let (width, pixels) = read_png(&png);
        let background = [255, 255, 255];
        assert_eq!(pixels[0], background, "{kind}: corner not the background");
        let ink = pixels.iter().filter(|p| **p != background).count();
        assert!(ink > pixels.len() / 200, "{kind}: only {ink} drawn pixels");
        // A data line in a palette colour (not grey, not white).
        let coloured = pixels
            .iter()
            .filter(|p| p.iter().max().unwrap() - p.iter().min().unwrap() > 80)
            .count();
        assert!(coloured > 100, "{kind}: only {coloured} coloured pixels");
        // The title, rasterised with the embedded font: black pixels in the
        // band between the top margin (34 px) and the frame, left of the
        // legend column (stage-mark labels are grey, 0x55, and do not count).
        let title_ink = pixels[30 * width..52 * width]
            .iter()
            .enumerate()
            .filter(|(i, p)| i % width < plot::LEGEND_X as usize && p.iter().all(|c| *c < 60))
            .count();
        assert!(
            title_ink > 200,
            "{kind}: title band has {title_ink} dark pixels"
        );
    }
}

#[test]
fn report_prints_stages_and_writes_plots() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pack.h5");
    write_one_sphere(&path);
    let text = report(&ReportOptions {
        file: path.clone(),
        out_dir: None,
    })
    .unwrap();
    for needle in [
        "particles          1",
        "periodic axes      x",
        "algorithm          alg2",
        "stages run         insert,delete,relax",
        "stage insert: 1 row,",
        "stage delete: 10 rows",
        "stage relax: 2000 rows, 20.0000 s (showing 30 evenly spaced rows and the last)",
        "stage refill: 3 rows, 0.1250 s",
        "stage empty: 0 rows",
        "pack.overlap.svg",
        "pack.fraction.svg",
        "pack.profile.svg",
        "pack.psd.svg",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    // The relax table: 31 data rows, the last one row 1999.
    let relax = text
        .split("stage relax")
        .nth(1)
        .unwrap()
        .split("\n\n")
        .next()
        .unwrap();
    assert_eq!(relax.lines().count(), 1 + 1 + 31);
    assert!(relax
        .lines()
        .last()
        .unwrap()
        .trim_start()
        .starts_with("19.99"));
    for kind in ["overlap", "fraction", "profile", "psd"] {
        let svg = std::fs::read_to_string(dir.path().join(format!("pack.{kind}.svg"))).unwrap();
        let doc = Svg::parse(&svg, kind);
        assert!(doc.lines > 0, "{kind}: no line drawn");
    }
    // Titles and axis labels are there, as text.
    let fraction = plot_of(&dir, "pack", "fraction");
    for label in [
        "Packing fraction against wall time",
        "wall time since the first stage started [s]",
        "packing fraction",
    ] {
        assert!(
            fraction.texts.iter().any(|t| t == label),
            "{label}: {:?}",
            fraction.texts
        );
    }
    let overlap = plot_of(&dir, "pack", "overlap");
    assert!(overlap
        .texts
        .iter()
        .any(|t| t == "max overlap / smaller radius"));
    // Only stages with a non-zero overlap are drawn on the overlap plot.
    assert!(
        overlap.legend.contains(&"relax".to_string()),
        "{:?}",
        overlap.legend
    );
    assert!(overlap.legend.contains(&"delete".to_string()));
    assert!(!overlap.legend.contains(&"refill".to_string()));
    assert!(fraction.legend.contains(&"refill".to_string()));
    // Stage starts are marked above the frame (left of the legend).
    assert!(fraction.texts.iter().filter(|t| *t == "refill").count() == 2);
    let profile = plot_of(&dir, "pack", "profile");
    for axis in ["x (periodic)", "y (walls)", "z (walls)"] {
        assert!(
            profile.legend.contains(&axis.to_string()),
            "{:?}",
            profile.legend
        );
    }
    let psd = plot_of(&dir, "pack", "psd");
    assert!(
        psd.legend.contains(&"written (1 spheres)".to_string()),
        "{:?}",
        psd.legend
    );
    assert!(psd.texts.iter().any(|t| t == "cumulative mass passing [%]"));
}

/// What a test reads from a plot: the document parsed as XML, its text
/// nodes, the legend entries (text right of [`plot::LEGEND_X`]) and the
/// number of drawn lines.
struct Svg {
    texts: Vec<String>,
    legend: Vec<String>,
    lines: usize,
}

impl Svg {
    fn parse(svg: &str, what: &str) -> Svg {
        let doc = roxmltree::Document::parse(svg)
            .unwrap_or_else(|e| panic!("{what}: not well-formed XML: {e}"));
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg", "{what}");
        assert_eq!(root.attribute("width"), Some("840"), "{what}");
        let mut texts = Vec::new();
        let mut legend = Vec::new();
        let mut lines = 0;
        for node in root.descendants() {
            match node.tag_name().name() {
                "text" => {
                    let t: String = node
                        .descendants()
                        .filter(|n| n.is_text())
                        .filter_map(|n| n.text())
                        .collect::<String>()
                        .trim()
                        .to_string();
                    let x: f64 = node
                        .attribute("x")
                        .and_then(|x| x.parse().ok())
                        .unwrap_or(0.0);
                    if x >= plot::LEGEND_X as f64 {
                        legend.push(t.clone());
                    }
                    texts.push(t);
                }
                "polyline" | "path" => lines += 1,
                _ => {}
            }
        }
        Svg {
            texts,
            legend,
            lines,
        }
    }
}

fn plot_of(dir: &tempfile::TempDir, stem: &str, kind: &str) -> Svg {
    let path = dir.path().join(format!("{stem}.{kind}.svg"));
    let svg = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Svg::parse(&svg, kind)
}

#[test]
fn out_dir_is_created_and_used() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.h5");
    write_one_sphere(&path);
    let out = dir.path().join("plots/deeper");
    let text = report(&ReportOptions {
        file: path,
        out_dir: Some(out.clone()),
    })
    .unwrap();
    assert!(out.join("p.profile.svg").exists());
    assert!(text.contains(&out.join("p.overlap.svg").display().to_string()));
    assert!(!dir.path().join("p.profile.svg").exists());
}

#[test]
fn one_centred_sphere_has_the_exact_profile() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("one.h5");
    let fraction = write_one_sphere(&path);
    let f = read_packing(&path).unwrap();
    let p = slab_profile(
        &f.position,
        &f.radius,
        f.box_lo,
        f.box_hi,
        [true, false, false],
        PROFILE_SLABS,
    );
    let width = 4.0 / PROFILE_SLABS as f64;
    for v in &p {
        let mean = v.iter().sum::<f64>() / PROFILE_SLABS as f64;
        assert!((mean - fraction).abs() < 1e-12);
        // Slab 20 spans [1.6, 1.68]: offsets a = -0.4 .. b = -0.32 from the
        // centre; pi * (r^2 (b - a) - (b^3 - a^3) / 3) with r = 1.
        let (a, b) = (-0.4f64, -0.32f64);
        let want = PI * ((b - a) - (b.powi(3) - a.powi(3)) / 3.0) / (width * 16.0);
        assert!((v[20] - want).abs() < 1e-12, "{} vs {want}", v[20]);
        assert_eq!(v[0], 0.0);
        assert!((v[24] - v[25]).abs() < 1e-12);
    }
}

#[test]
fn bad_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.h5");
    let err = report(&ReportOptions {
        file: missing.clone(),
        out_dir: None,
    })
    .unwrap_err();
    assert!(
        matches!(&err, Error::Output { path, .. } if path == &missing),
        "{err}"
    );
    let junk = dir.path().join("junk.h5");
    std::fs::write(&junk, b"not hdf5 at all").unwrap();
    let err = report(&ReportOptions {
        file: junk,
        out_dir: None,
    })
    .unwrap_err();
    assert!(matches!(err, Error::Output { .. }), "{err}");
    // HDF5, but not a packing.
    let other = dir.path().join("other.h5");
    hdf5::File::create(&other)
        .unwrap()
        .create_group("x")
        .unwrap();
    let err = report(&ReportOptions {
        file: other,
        out_dir: None,
    })
    .unwrap_err();
    assert!(
        err.to_string().contains("not a readable packing file"),
        "{err}"
    );
    // An output directory that is a file.
    let good = dir.path().join("good.h5");
    write_one_sphere(&good);
    let err = report(&ReportOptions {
        file: good,
        out_dir: Some(junk_path(&dir)),
    })
    .unwrap_err();
    assert!(matches!(err, Error::Output { .. }), "{err}");
}

fn junk_path(dir: &tempfile::TempDir) -> PathBuf {
    dir.path().join("junk.h5")
}

#[test]
fn sampled_rows_are_even_and_end_with_the_last() {
    assert_eq!(sampled_rows(5), vec![0, 1, 2, 3, 4]);
    assert_eq!(sampled_rows(31).len(), 31);
    let v = sampled_rows(1000);
    assert_eq!(v.len(), 31);
    assert_eq!((v[0], v[1], v[29], v[30]), (0, 33, 965, 999));
}
