//! The independent checker (tests/tools/check_packing.py) is itself tested:
//! it accepts packgen's files, gives the same figures whatever its memory
//! chunk, and rejects files broken on purpose (written with packgen's
//! writer, then edited with HDF5), each for the right reason.

use crate::common::*;
use packgen::comm::Local;
use packgen::trace::RunTrace;
use packgen::write::{write_packing, FileAttributes, LocalParticles, RadiusColumn};
use std::f64::consts::PI;
use std::path::Path;

const TEST: &str = "the checker's self-test";

/// A sphere: centre, radius, id.
type Sphere = ([f64; 3], f64, u64);

/// Four spheres well apart in the box [0, 10]^3.
fn apart() -> Vec<Sphere> {
    vec![
        ([2.0, 2.0, 2.0], 1.0, 0),
        ([5.0, 2.0, 2.0], 1.0, 1),
        ([2.0, 5.0, 2.0], 0.5, 2),
        ([8.0, 8.0, 8.0], 1.0, 3),
    ]
}

fn fraction(spheres: &[Sphere]) -> f64 {
    spheres
        .iter()
        .map(|s| 4.0 / 3.0 * PI * s.1.powi(3))
        .sum::<f64>()
        / 1000.0
}

/// Writes `spheres` with packgen's writer; the packing_fraction attribute
/// is the true one times `fraction_factor`.
fn write(path: &Path, spheres: &[Sphere], periodic: [u8; 3], fraction_factor: f64) {
    let position: Vec<[f64; 3]> = spheres.iter().map(|s| s.0).collect();
    let radius: Vec<f64> = spheres.iter().map(|s| s.1).collect();
    let id: Vec<u64> = spheres.iter().map(|s| s.2).collect();
    let particles = LocalParticles {
        position: &position,
        radius: RadiusColumn::PerParticle(&radius),
        id: &id,
    };
    let attrs = FileAttributes {
        box_lo: [0.0; 3],
        box_hi: [10.0; 3],
        periodic,
        seed: 1,
        algorithm: "test".into(),
        packing_fraction: fraction(spheres) * fraction_factor,
        target_fraction: None,
        n_particles: spheres.len() as u64,
        n_ranks: 1,
        packgen_version: "test".into(),
        scene: String::new(),
        max_overlap: 0.0,
        overlapping_pairs: 0,
        stages_run: String::new(),
        passing: None,
        bed: None,
    };
    write_packing(path, &Local, &particles, &attrs, &RunTrace::default(), &[])
        .unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// The checker's verdict on `file`, once with one slab and once with
/// one sphere per slab (the chunked path); both must agree.
fn verdict(file: &Path, tol: &str) -> Option<Verdict> {
    let whole = run_checker(file, &["--tol", tol], TEST)?;
    let chunked = run_checker(file, &["--tol", tol, "--chunk", "1"], TEST)?;
    assert_eq!(
        (whole.code, field(&whole.report, "near_pairs")),
        (chunked.code, field(&chunked.report, "near_pairs")),
        "one slab and one sphere per slab disagree on {}:\n{}\n{}",
        file.display(),
        whole.report,
        chunked.report
    );
    Some(whole)
}

/// The text of a field of the checker's JSON line.
fn field<'a>(report: &'a str, name: &str) -> &'a str {
    let key = format!("\"{name}\": ");
    let Some(at) = report.find(&key) else {
        return "";
    };
    let rest = &report[at + key.len()..];
    &rest[..rest.find([',', '}']).unwrap_or(rest.len())]
}

/// Asserts the checker accepts `spheres`.
fn accepted(dir: &Path, what: &str, spheres: &[Sphere], periodic: [u8; 3], tol: &str) {
    let file = dir.join(format!("{what}.h5"));
    write(&file, spheres, periodic, 1.0);
    if let Some(v) = verdict(&file, tol) {
        assert!(
            v.ok,
            "{what}: the checker rejects a valid file: {}",
            v.report
        );
    }
}

/// Asserts the checker rejects `file` (exit 1) naming `check`.
fn rejected_file(file: &Path, what: &str, check: &str) {
    if let Some(v) = verdict(file, "1e-9") {
        assert_eq!(v.code, Some(1), "{what}: not rejected: {}", v.report);
        assert!(
            v.report.contains(&format!("{check}:")),
            "{what}: rejected, but not for '{check}': {}",
            v.report
        );
    }
}

fn rejected(dir: &Path, what: &str, spheres: &[Sphere], periodic: [u8; 3], check: &str) {
    let file = dir.join(format!("{what}.h5"));
    write(&file, spheres, periodic, 1.0);
    rejected_file(&file, what, check);
}

/// `apart()` with sphere k replaced.
fn with(k: usize, sphere: Sphere) -> Vec<Sphere> {
    let mut s = apart();
    s[k] = sphere;
    s
}

#[test]
fn checker_accepts_valid_files_and_tolerances_are_relative() {
    let dir = tempdir();
    let d = dir.path();
    accepted(d, "apart", &apart(), [0; 3], "1e-9");
    accepted(d, "apart_periodic", &apart(), [1, 1, 1], "1e-9");
    // Touching exactly, and through the periodic boundary (x: 0.9 and 9.1,
    // 1.8 apart via the boundary, 2 radii of 0.9).
    accepted(
        d,
        "touching",
        &with(1, ([4.0, 2.0, 2.0], 1.0, 1)),
        [0; 3],
        "1e-9",
    );
    let across = [([0.9, 5.0, 5.0], 0.9, 7), ([9.1, 5.0, 5.0], 0.9, 8)];
    accepted(d, "touching_across", &across, [1, 0, 0], "1e-9");
    // 0.05 overlap with radii 1 and 0.1: 0.5 relative to the smaller radius.
    let small = with(2, ([3.05, 2.0, 2.0], 0.1, 2));
    accepted(d, "small_overlap_within_tol", &small, [0; 3], "0.6");
    rejected(d, "small_overlap", &small, [0; 3], "overlap");
}

#[test]
fn checker_rejects_broken_files_for_the_right_reason() {
    let dir = tempdir();
    let d = dir.path();
    rejected(
        d,
        "overlap",
        &with(1, ([3.5, 2.0, 2.0], 1.0, 1)),
        [0; 3],
        "overlap",
    );
    // 1.2 apart only through the periodic boundary of x.
    let across = [([0.6, 5.0, 5.0], 1.0, 7), ([9.4, 5.0, 5.0], 1.0, 8)];
    rejected(d, "overlap_across_x", &across, [1, 1, 1], "overlap");
    let across_z = [([5.0, 5.0, 0.6], 1.0, 7), ([5.0, 5.0, 9.4], 1.0, 8)];
    rejected(d, "overlap_across_z", &across_z, [0, 0, 1], "overlap");
    // The same spheres with walls: they cross the walls instead.
    rejected(d, "wall_x", &across, [0; 3], "walls");
    rejected(d, "wall_z", &across_z, [1, 1, 0], "walls");
    rejected(
        d,
        "at_hi",
        &with(3, ([10.0, 8.0, 8.0], 1.0, 3)),
        [1, 0, 0],
        "wrapped",
    );
    rejected(
        d,
        "below_lo",
        &with(3, ([8.0, -0.5, 8.0], 1.0, 3)),
        [0, 1, 0],
        "wrapped",
    );
    rejected(
        d,
        "duplicate_id",
        &with(3, ([8.0, 8.0, 8.0], 1.0, 0)),
        [0; 3],
        "ids",
    );
    rejected(
        d,
        "nan",
        &with(3, ([8.0, f64::NAN, 8.0], 1.0, 3)),
        [0; 3],
        "finite",
    );

    let wrong_fraction = d.join("fraction.h5");
    write(&wrong_fraction, &apart(), [0; 3], 1.0 + 1e-7);
    rejected_file(&wrong_fraction, "fraction", "fraction");

    let wrong_count = d.join("count.h5");
    write(&wrong_count, &apart(), [0; 3], 1.0);
    {
        let f = open_h5(&wrong_count, true);
        f.attr("n_particles").unwrap().write_scalar(&5u64).unwrap();
    }
    rejected_file(&wrong_count, "n_particles", "n_particles");

    let junk = d.join("junk.h5");
    std::fs::write(&junk, b"not an HDF5 file").unwrap();
    if let Some(v) = run_checker(&junk, &[], TEST) {
        assert_eq!(v.code, Some(2), "an unusable file: {}", v.report);
    }
}

#[test]
fn checker_figures_do_not_depend_on_its_chunk() {
    // A dense polydisperse packgen file with periodic x and walls on y, z:
    // one slab and many slabs find the same near pairs (`verdict` asserts it).
    let dir = tempdir();
    ok(
        dir.path(),
        &[
            "-q",
            "--box",
            "16,8,8",
            "--periodic",
            "x",
            "--psd",
            "uniform:0.5,1.0",
            "--target-fraction",
            "0.5",
            "-o",
            "p.h5",
        ],
    );
    if let Some(v) = verdict(&dir.path().join("p.h5"), "1e-6") {
        assert!(v.ok, "{}", v.report);
        let near: u64 = field(&v.report, "near_pairs").parse().unwrap();
        assert!(near > 100, "a dense packing has near pairs: {}", v.report);
    }
}

#[test]
fn a_lock_a_child_inherited_does_not_block_the_tests_own_opens() {
    // The CI failure of 2026-12-25 made on purpose: a file this process
    // wrote is still open (HDF5 does not open with close-on-exec) when a
    // child is spawned, so the child holds the file's lock after this
    // process has closed it. A locking open then fails; `open_h5` does not.
    let dir = tempdir();
    let path = dir.path().join("held.h5");
    let mut child = {
        let _file = hdf5::File::create(&path).unwrap();
        std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("sleep runs")
    };
    let locking = hdf5::File::open_rw(&path).map(drop);
    let unlocked = std::panic::catch_unwind(|| drop(open_h5(&path, true)));
    child.kill().unwrap();
    child.wait().unwrap();
    let err = locking.expect_err("the child's inherited lock blocks a locking open");
    assert!(err.to_string().contains("lock"), "{err}");
    assert!(
        unlocked.is_ok(),
        "open_h5 is not blocked by the child's lock"
    );
}
