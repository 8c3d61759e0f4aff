//! Tests of the `export` module: chunked reads give the same bytes as one
//! read, reads never exceed the chunk, and the format details.

use super::*;
use crate::comm::Local;
use crate::trace::RunTrace;
use crate::write::{write_packing, FileAttributes, LocalParticles, RadiusColumn};

/// A small packing file with irregular values (not a real packing: the
/// exporter does not care about overlaps).
fn sample_file(dir: &Path, n: usize) -> PathBuf {
    let path = dir.join("sample.h5");
    let position: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let t = i as f64;
            [0.1 + t / 7.0, 1.0 / (t + 3.0), 2.0 + (t * 0.37).sin()]
        })
        .collect();
    let radius: Vec<f64> = (0..n).map(|i| 0.05 + (i as f64).sqrt() / 1e3).collect();
    let id: Vec<u64> = (0..n as u64).map(|i| (i << 33) ^ 0xABCD_EF01).collect();
    let attrs = FileAttributes {
        box_lo: [0.0, -0.5, 1.0],
        box_hi: [10.0, 2.5, 3.5],
        periodic: [1, 0, 1],
        seed: 3,
        algorithm: "2".into(),
        packing_fraction: 0.123_456_789_012_345_67,
        target_fraction: None,
        n_particles: n as u64,
        n_ranks: 1,
        packgen_version: "test".into(),
        scene: String::new(),
        max_overlap: 0.0,
        overlapping_pairs: 0,
        stages_run: "insert".into(),
        passing: None,
        bed: None,
    };
    let particles = LocalParticles {
        position: &position,
        radius: RadiusColumn::PerParticle(&radius),
        id: &id,
    };
    write_packing(&path, &Local, &particles, &attrs, &RunTrace::default(), &[]).unwrap();
    path
}

fn options(file: &Path, format: Format, chunk_rows: usize) -> ExportOptions {
    ExportOptions {
        file: file.to_path_buf(),
        format,
        output: file.with_extension("out"),
        density: 2500.0,
        chunk_rows,
        force: false,
        show_progress: false,
    }
}

/// The export as bytes, and the largest read the reader made.
fn export_bytes(file: &Path, format: Format, chunk_rows: usize) -> (Vec<u8>, usize) {
    let o = options(file, format, chunk_rows);
    let reader = PackingReader::open(file, chunk_rows).unwrap();
    let mut sink = Sink::new(Vec::new(), &o.output);
    write_format(&reader, &o, &mut sink).unwrap();
    (sink.into_inner(), reader.largest_read())
}

/// The index of the first byte after the `_` that opens the appended data.
fn appended_start(vtp: &[u8]) -> usize {
    let marker = b"<AppendedData encoding=\"raw\">";
    let at = vtp.windows(marker.len()).position(|w| w == marker).unwrap();
    at + marker.len()
        + vtp[at + marker.len()..]
            .iter()
            .position(|&b| b == b'_')
            .unwrap()
        + 1
}

const FORMATS: [Format; 4] = [Format::Lammps, Format::Yade, Format::Csv, Format::Vtk];

#[test]
fn chunked_reads_give_the_bytes_of_one_read_and_stay_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let n = 50;
    let file = sample_file(dir.path(), n);
    for format in FORMATS {
        let (whole, largest_whole) = export_bytes(&file, format, n);
        assert_eq!(largest_whole, n, "{format:?}: one chunk reads every row");
        for chunk in [1, 3, 7, 49] {
            let (parts, largest) = export_bytes(&file, format, chunk);
            assert!(
                largest <= chunk && largest > 0,
                "{format:?}: a read of {largest} rows with chunk {chunk}"
            );
            assert!(
                parts == whole,
                "{format:?}: chunk {chunk} changes the output"
            );
        }
    }
}

#[test]
fn the_loop_visits_every_row_once_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let file = sample_file(dir.path(), 23);
    let reader = PackingReader::open(&file, 5).unwrap();
    let whole = reader.read(0..23, Columns::ALL).unwrap();
    let mut next = 0;
    let mut ids = Vec::new();
    reader
        .for_each_chunk(Columns::ALL, |c| {
            assert_eq!(c.start, next);
            assert!(c.len <= 5);
            assert_eq!(c.position.len(), 3 * c.len);
            assert_eq!(c.radius[..], whole.radius[c.start..c.start + c.len]);
            next += c.len;
            ids.extend_from_slice(&c.id);
            Ok(())
        })
        .unwrap();
    assert_eq!(next, 23);
    assert_eq!(ids, whole.id);
}

#[test]
fn empty_packing_exports_headers_only() {
    let dir = tempfile::tempdir().unwrap();
    let file = sample_file(dir.path(), 0);
    let (csv, _) = export_bytes(&file, Format::Csv, 4);
    assert_eq!(csv, b"x,y,z,r,id\n");
    let (vtp, _) = export_bytes(&file, Format::Vtk, 4);
    let start = appended_start(&vtp);
    // Five empty arrays: five zero byte counts, then the footer.
    assert_eq!(vtp[start..start + 40], [0u8; 40]);
    assert_eq!(&vtp[start + 40..], vtk::FOOTER.as_bytes());
}

#[test]
fn vtk_size_matches_the_offsets() {
    let dir = tempfile::tempdir().unwrap();
    let n = 17u64;
    let file = sample_file(dir.path(), n as usize);
    let (vtp, _) = export_bytes(&file, Format::Vtk, 4);
    let start = appended_start(&vtp);
    let o = vtk::offsets(n);
    // Each block: its u64 byte count, then the bytes; the footer follows.
    for (k, (_, bytes)) in vtk::ARRAYS.iter().enumerate() {
        let at = start + o[k] as usize;
        let size = u64::from_le_bytes(vtp[at..at + 8].try_into().unwrap());
        assert_eq!(size, bytes * n, "array {k}");
    }
    let end = start + o[4] as usize + 8 + 8 * n as usize;
    assert_eq!(&vtp[end..], vtk::FOOTER.as_bytes());
}

#[test]
fn lammps_header_states_the_boundary_and_box() {
    assert_eq!(lammps::boundary_line([true, true, false]), "boundary p p f");
    assert_eq!(lammps::boundary_line([false; 3]), "boundary f f f");
    let dir = tempfile::tempdir().unwrap();
    let file = sample_file(dir.path(), 4);
    let (text, _) = export_bytes(&file, Format::Lammps, 4);
    let text = String::from_utf8(text).unwrap();
    assert!(text.contains("boundary p f p"), "{text}");
    assert!(text.contains("\n4 atoms\n1 atom types\n"), "{text}");
    assert!(text.contains("\n-0.5 2.5 ylo yhi\n"), "{text}");
    let atoms: Vec<&str> = text
        .split("Atoms # sphere\n\n")
        .nth(1)
        .unwrap()
        .lines()
        .collect();
    assert_eq!(atoms.len(), 4);
    let first: Vec<&str> = atoms[0].split(' ').collect();
    assert_eq!(first[..4], ["1", "1", "0.1", "2500"]);
}

#[test]
fn formats_and_densities_parse_or_name_the_option() {
    assert_eq!(Format::parse("LAMMPS").unwrap(), Format::Lammps);
    assert_eq!(Format::parse("vtp").unwrap(), Format::Vtk);
    let e = Format::parse("xyz").unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("--format") && e.to_string().contains(Format::ALLOWED));
    assert_eq!(parse_density("2500").unwrap(), 2500.0);
    for bad in ["0", "-1", "nan", "inf", "abc", ""] {
        let e = parse_density(bad).unwrap_err();
        assert!(e.to_string().contains("--density"), "{bad}: {e}");
    }
}

#[test]
fn failed_export_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let file = sample_file(dir.path(), 3);
    let mut o = options(&file, Format::Csv, 2);
    o.output = dir.path().join("no-such-dir").join("out.csv");
    assert_eq!(export(&o).unwrap_err().exit_code(), 2);
    o.output = dir.path().join("out.csv");
    o.chunk_rows = 0;
    assert_eq!(export(&o).unwrap_err().exit_code(), 2);
    assert!(!o.output.exists());
    let names: Vec<_> = fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 2, "only the packing and its sidecar");
    o.chunk_rows = 2;
    assert_eq!(export(&o).unwrap(), 3);
    assert!(o.output.exists());
}
