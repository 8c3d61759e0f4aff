//! Sieve tables end to end: `--psd table:FILE.csv` and `psd_basis`, the
//! d10/d50/d90 by mass and by number in the summary and the file, where a relative table path is read
//! from, and refusals of bad tables.

use crate::common::*;
use crate::sizes::{ks_distance, ks_p_value};
use packgen::psd::{Basis, Table};
use std::fs;
use std::path::Path;

/// A narrow sand curve (a factor 4 in diameter), by mass.
const SIEVE: &str =
    "# sieve analysis\ndiameter, percent passing\n0.5, 0\n0.7, 20\n1.0, 55\n1.4, 90\n2.0, 100\n";

/// The `d10 d50 d90 mass` line of a summary.
fn printed_passing(stderr: &str) -> [f64; 3] {
    printed_line(stderr, "d10 d50 d90 mass")
}

/// The three numbers of the summary line that starts with `start`.
fn printed_line(stderr: &str, start: &str) -> [f64; 3] {
    let line = stderr
        .lines()
        .find(|l| l.trim_start().starts_with(start))
        .unwrap_or_else(|| panic!("no d10/d50/d90 line in\n{stderr}"));
    let v: Vec<f64> = line
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    [v[0], v[1], v[2]]
}

/// Brute force from the file: the first diameter (sorted) at which the
/// cumulative d³ reaches the fraction `q` of the total.
fn passing_of(radii: &[f64], q: f64) -> f64 {
    let mut r = radii.to_vec();
    r.sort_by(f64::total_cmp);
    let total: f64 = r.iter().map(|x| x * x * x).sum();
    let mut acc = 0.0;
    for x in &r {
        acc += x * x * x;
        if acc >= q * total * (1.0 - 1e-12) {
            return 2.0 * x;
        }
    }
    2.0 * r[r.len() - 1]
}

/// Brute force by number: the smallest diameter with at least `q` of the
/// spheres at or below it.
fn number_passing_of(radii: &[f64], q: u32) -> f64 {
    let mut r = radii.to_vec();
    r.sort_by(f64::total_cmp);
    2.0 * r[(q as usize * r.len()).div_ceil(100) - 1]
}

/// The summary prints d10/d50/d90 by mass and by number, and the file holds
/// the same values as attributes (`d10_d50_d90_mass`, `d10_d50_d90_number`),
/// both equal to a brute-force count over the written radii; one radius
/// writes neither.
#[test]
fn summary_and_file_report_d10_d50_d90_by_number_and_mass_and_the_mean_and_sd() {
    let dir = tempdir();
    let args = [
        "--box",
        "16,12,10",
        "--periodic",
        "xyz",
        "--psd",
        "uniform:0.3,1.0",
        "--algorithm",
        "1",
        "-o",
        "p.h5",
    ];
    let stderr = String::from_utf8_lossy(&ok(dir.path(), &args).stderr).into_owned();
    let file = read(&dir.path().join("p.h5"));
    let passing = file.passing.expect("the file holds d10/d50/d90");
    let number = printed_line(&stderr, "d10 d50 d90 number");
    let mass = check_printed_against_file(&stderr, &file.radius);
    for (k, q) in [10, 50, 90].into_iter().enumerate() {
        let exact = number_passing_of(&file.radius, q);
        assert_eq!(passing.number[k], exact, "d{q} by number");
        assert!((number[k] - exact).abs() < 1e-6, "printed d{q} by number");
        let by_mass = passing_of(&file.radius, f64::from(q) / 100.0);
        assert!((passing.mass[k] - by_mass).abs() < 1e-12, "d{q} by mass");
        assert!((mass[k] - by_mass).abs() < 1e-6);
    }
    // Small spheres are the many, large ones hold the mass.
    assert!(passing.number[1] < passing.mass[1]);
    // The diameters' mean and spread by number, printed and in the file.
    let n = file.radius.len() as f64;
    let mean = file.radius.iter().map(|r| 2.0 * r).sum::<f64>() / n;
    let sd = (file
        .radius
        .iter()
        .map(|r| (2.0 * r - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    assert!(
        (passing.mean_sd[0] - mean).abs() < 1e-12,
        "{:?} against {mean}",
        passing.mean_sd
    );
    assert!(
        (passing.mean_sd[1] - sd).abs() < 1e-9,
        "{:?} against {sd}",
        passing.mean_sd
    );
    let line = stderr
        .lines()
        .find(|l| l.trim_start().starts_with("diameter mean sd"))
        .unwrap_or_else(|| panic!("no mean and sd line in\n{stderr}"));
    let printed: Vec<f64> = line
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    assert!(
        (printed[0] - mean).abs() < 1e-6 && (printed[1] - sd).abs() < 1e-6,
        "{line}"
    );
    ok(
        dir.path(),
        &["--box", "16,12,10", "--algorithm", "1", "-o", "m.h5"],
    );
    assert_eq!(read(&dir.path().join("m.h5")).passing, None);
}

fn check_printed_against_file(stderr: &str, radii: &[f64]) -> [f64; 3] {
    let printed = printed_passing(stderr);
    for (p, q) in printed.iter().zip([0.1, 0.5, 0.9]) {
        let exact = passing_of(radii, q);
        // Printed with 6 decimals.
        assert!(
            (p - exact).abs() < 1e-6,
            "d{} printed {p}, file {exact}",
            q * 100.0
        );
    }
    printed
}

/// With relaxation (`--target-fraction` above what deletion reaches) in a
/// periodic box, the spheres written are the spheres drawn (random deletion
/// to the target does not look at sizes): a KS test of the written
/// diameters against the table passes at p = 0.01, and the printed d50 is
/// the table's within 2 %.
#[test]
fn relaxed_table_run_writes_the_table_distribution() {
    let dir = tempdir();
    fs::write(dir.path().join("sieve.csv"), SIEVE).unwrap();
    let out = ok(
        dir.path(),
        &[
            "--box",
            "20,20,20",
            "--periodic",
            "xyz",
            "--psd",
            "table:sieve.csv",
            "--target-fraction",
            "0.5",
            "-o",
            "t.h5",
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let file = read(&dir.path().join("t.h5"));
    assert!(file.radius.len() > 5000, "{}", file.radius.len());
    let printed = check_printed_against_file(&stderr, &file.radius);
    let table = Table::parse(Path::new("sieve.csv"), SIEVE, Basis::Mass).unwrap();
    let d = ks_distance(&file.radius, |r| table.number_cdf(2.0 * r));
    let p = ks_p_value(d, file.radius.len());
    assert!(p >= 0.01, "KS distance {d}: p = {p}");
    let d50 = table.mass_quantile(0.5);
    assert!(
        (printed[1] / d50 - 1.0).abs() < 0.02,
        "d50 {} vs table {d50}",
        printed[1]
    );
    assert!(printed[0] < printed[1] && printed[1] < printed[2]);
    assert!(file.radius.iter().all(|&r| (0.25..=1.0).contains(&r)));
    if let Some(ok) = independent_check(&dir.path().join("t.h5"), "1e-5") {
        assert!(ok, "check_packing rejects the relaxed table packing");
    }
}

/// Deletion keeps smaller spheres (a large sphere overlaps more candidates,
/// so algorithm 2 deletes it first), and walls drop drawn spheres that
/// cross them, more often large ones: the written d50 by mass is well below
/// the table's. The summary still reports exactly the file's d10/d50/d90.
#[test]
fn deletion_with_a_table_is_biased_to_small_spheres_and_says_so() {
    let dir = tempdir();
    fs::create_dir(dir.path().join("scenes")).unwrap();
    fs::write(dir.path().join("scenes/sieve.csv"), SIEVE).unwrap();
    // The table path in a scene file is relative to the scene file.
    fs::write(
        dir.path().join("scenes/s.toml"),
        "box = [16, 16, 16]\npsd = \"table:sieve.csv\"\nalgorithm = 2\noutput = \"d.h5\"\n",
    )
    .unwrap();
    let out = ok(dir.path(), &["scenes/s.toml"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let file = read(&dir.path().join("d.h5"));
    let printed = check_printed_against_file(&stderr, &file.radius);
    let table = Table::parse(Path::new("sieve.csv"), SIEVE, Basis::Mass).unwrap();
    let d50 = table.mass_quantile(0.5);
    assert!(
        printed[1] < 0.9 * d50 && printed[1] > table.d_min(),
        "d50 {} vs table {d50}",
        printed[1]
    );
    assert!(
        file.scene.contains("psd_basis = \"mass\""),
        "{}",
        file.scene
    );
    assert!(file
        .scene
        .contains("sieve table (diameter, percent passing): 0.5 0.0; 0.7 20.0"));
    // The report draws the sieve curve with the table beside it, and
    // prints the same d10/d50/d90.
    let out = ok(dir.path(), &["report", "d.h5"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(printed_passing(&text), printed, "{text}");
    let svg = fs::read_to_string(dir.path().join("d.psd.svg")).unwrap();
    assert!(roxmltree::Document::parse(&svg).is_ok());
    for label in [
        "table (by mass)",
        "cumulative mass passing [%]",
        "written (",
    ] {
        assert!(svg.contains(label), "psd plot lacks {label}");
    }
    // The same curve read by number holds far more large spheres, so its
    // written d50 by mass is larger.
    fs::write(
        dir.path().join("scenes/n.toml"),
        "box = [16, 16, 16]\npsd = \"table:sieve.csv\"\npsd_basis = \"number\"\nalgorithm = 2\noutput = \"n.h5\"\n",
    )
    .unwrap();
    let out = ok(dir.path(), &["scenes/n.toml"]);
    let by_number = printed_passing(&String::from_utf8_lossy(&out.stderr));
    assert!(by_number[1] > printed[1], "{by_number:?} vs {printed:?}");
    // On the command line a relative path is relative to the working directory.
    let out = run_in(dir.path(), {
        let mut c = packgen();
        c.args(["--psd", "table:sieve.csv", "-o", "x.h5"]);
        c
    });
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
}

/// A bad table is refused with exit 2 and one line naming --psd, the file,
/// the line and the problem; nothing is written.
#[test]
fn bad_tables_are_refused_naming_the_line() {
    for (text, needle) in [
        ("0.5,0\n1.0,60\n0.8,50\n2,100\n", "line 3"),
        ("0.5,0\n1.0,60\n2,90\n", "not 100"),
        ("0.5,0\n", "at least 2"),
        ("0.5,0\n1.0,-3\n2,100\n", "outside 0-100"),
        ("-0.5,0\n2,100\n", "positive"),
    ] {
        let dir = tempdir();
        fs::write(dir.path().join("bad.csv"), text).unwrap();
        let mut cmd = packgen();
        cmd.args(["--psd", "table:bad.csv", "-o", "out.h5"]);
        let out = run_in(dir.path(), cmd);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{text:?}: {stderr}");
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        for n in ["--psd", "bad.csv", needle] {
            assert!(lines[0].contains(n), "{text:?}: {} lacks {n}", lines[0]);
        }
        assert!(!dir.path().join("out.h5").exists());
    }
    let dir = tempdir();
    let mut cmd = packgen();
    cmd.args([
        "--psd",
        "uniform:0.5,1",
        "--psd-basis",
        "number",
        "-o",
        "o.h5",
    ]);
    let out = run_in(dir.path(), cmd);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--psd-basis"));
}
