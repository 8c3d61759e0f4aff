//! Whole runs on one process: the default scene, the output contract, and
//! independence from the thread count.

use crate::common::*;
use std::f64::consts::PI;

#[test]
fn default_scene_writes_a_valid_packing_and_sidecar() {
    let dir = tempdir();
    let out = ok(dir.path(), &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    for word in [
        "particles",
        "packing fraction",
        "overlapping pairs",
        "max overlap",
        "stage times",
    ] {
        assert!(stderr.contains(word), "summary lacks '{word}': {stderr}");
    }
    let h5 = dir.path().join("packing.h5");
    assert!(dir.path().join("packing.xmf").exists());
    let file = read(&h5);
    assert_eq!(file.box_lo, [0.0; 3]);
    assert_eq!(file.box_hi, [20.0; 3]);
    assert_eq!(file.periodic, [0; 3]);
    assert_eq!(file.n_ranks, 1);
    assert_eq!(file.algorithm, "2");
    assert!(file.scene.contains("box = [20.0, 20.0, 20.0]"));
    // The reported packing fraction is the one the data gives.
    let phi: f64 = file
        .radius
        .iter()
        .map(|r| 4.0 / 3.0 * PI * r.powi(3))
        .sum::<f64>()
        / 8000.0;
    assert!(
        (phi - file.packing_fraction).abs() < 1e-12,
        "{phi} vs {}",
        file.packing_fraction
    );
    assert!(
        file.packing_fraction > 0.2 && file.packing_fraction < 0.35,
        "phi {}",
        file.packing_fraction
    );
    // Canonical order: cell, then id (the cell is the id's upper bits).
    assert!(file.id.windows(2).all(|w| w[0] < w[1]));
    let stages: Vec<&str> = file.diagnostics.iter().map(|d| d.0.as_str()).collect();
    assert!(
        stages.contains(&"insert") && stages.contains(&"delete"),
        "{stages:?}"
    );
    let delete = &file.diagnostics.iter().find(|d| d.0 == "delete").unwrap().1;
    assert!(delete.len() > 2, "one row per round");
    assert!((delete.last().unwrap()[2] - file.packing_fraction).abs() < 1e-12);
    if let Some(ok) = independent_check(&h5, "1e-9") {
        assert!(ok, "check_packing rejects the default packing");
    }
}

#[test]
fn scene_file_and_overrides() {
    let dir = tempdir();
    std::fs::write(
        dir.path().join("scene.toml"),
        "box = [12, 10, 8]\norigin = [1e6, -5, 0]\npsd = \"uniform:0.5,1.0\"\nperiodic = \"xz\"\nalgorithm = 1\nseed = 4\noutput = \"a.h5\"\n",
    )
    .unwrap();
    ok(dir.path(), &["-q", "scene.toml", "--seed", "5"]);
    let file = read(&dir.path().join("a.h5"));
    assert_eq!(file.seed, 5);
    assert_eq!(file.periodic, [1, 0, 1]);
    assert_eq!(file.box_lo, [1e6, -5.0, 0.0]);
    assert!(file.radius.iter().all(|&r| (0.5..=1.0).contains(&r)));
    assert!(file.radius.iter().any(|&r| r != file.radius[0]));
    if let Some(ok) = independent_check(&dir.path().join("a.h5"), "1e-9") {
        assert!(ok);
    }
}

#[test]
fn target_fraction_is_met_from_above() {
    let dir = tempdir();
    ok(
        dir.path(),
        &["-q", "--target-fraction", "0.2", "-o", "t.h5"],
    );
    let file = read(&dir.path().join("t.h5"));
    let one = 4.0 / 3.0 * PI / 8000.0;
    assert!(
        file.packing_fraction <= 0.2 && file.packing_fraction > 0.2 - one,
        "{}",
        file.packing_fraction
    );
}

#[test]
fn same_packing_on_any_number_of_threads() {
    for args in [
        vec![
            "--psd",
            "uniform:0.4,1.0",
            "--periodic",
            "xyz",
            "--algorithm",
            "2",
            "--box",
            "16,12,12",
        ],
        vec![
            "--algorithm",
            "1",
            "--box",
            "16,12,12",
            "--insertion-fraction",
            "3",
        ],
    ] {
        let dir = tempdir();
        let mut one = args.clone();
        one.extend(["-q", "--threads", "1", "-o", "one.h5"]);
        let mut two = args.clone();
        two.extend(["-q", "--threads", "2", "-o", "two.h5"]);
        ok(dir.path(), &one);
        ok(dir.path(), &two);
        assert_same_particles(
            &read(&dir.path().join("one.h5")),
            &read(&dir.path().join("two.h5")),
            "threads 1 vs 2",
        );
    }
}

#[test]
fn help_explains_every_option() {
    let dir = tempdir();
    let out = ok(dir.path(), &["--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for opt in [
        "--box",
        "--origin",
        "--radius",
        "--psd",
        "--psd-clip",
        "--periodic",
        "--algorithm",
        "--insertion-fraction",
        "--min-overlaps",
        "--overlap-threshold",
        "--target-fraction",
        "--best-effort",
        "--seed",
        "--output",
        "--force",
        "--quiet",
        "--threads",
        "--count",
    ] {
        assert!(text.contains(opt), "--help lacks {opt}");
    }
    // Every option's own text follows it (not the next option's).
    let line = |opt: &str| {
        text.lines()
            .find(|l| l.trim_start().starts_with(opt))
            .unwrap_or_else(|| panic!("no --help line for {opt}"))
            .to_string()
    };
    assert!(
        line("--threads").contains("Threads per rank"),
        "{}",
        line("--threads")
    );
    assert!(
        !line("--growth-steps").contains("Threads"),
        "{}",
        line("--growth-steps")
    );
}

#[test]
fn dense_targets_switch_to_relaxation_and_hold() {
    let dir = tempdir();
    // No algorithm named: a target beyond deletion's reach relaxes.
    ok(
        dir.path(),
        &[
            "-q",
            "--box",
            "16,16,16",
            "--periodic",
            "xyz",
            "--target-fraction",
            "0.6",
            "-o",
            "d.h5",
        ],
    );
    let file = read(&dir.path().join("d.h5"));
    assert_eq!(file.algorithm, "relax");
    assert!(file.packing_fraction >= 0.6, "{}", file.packing_fraction);
    assert!(file
        .diagnostics
        .iter()
        .any(|d| d.0 == "relax" && !d.1.is_empty()));
    if let Some(ok) = independent_check(&dir.path().join("d.h5"), "1e-6") {
        assert!(ok, "check_packing rejects the relaxed packing");
    }
    // A target algorithm 2 misses, with no algorithm named, falls back to relaxation.
    ok(
        dir.path(),
        &[
            "-q",
            "--box",
            "16,16,16",
            "--target-fraction",
            "0.29",
            "-o",
            "e.h5",
        ],
    );
    assert_eq!(read(&dir.path().join("e.h5")).algorithm, "relax");
}

/// FIRE's first time step (`relax::fire::first_step`): 0.5 for a quench
/// of one radius, 0.1 for a mixture, a growth schedule or gravity, as the
/// first progress line of each run says.
#[test]
fn a_quench_of_one_radius_starts_at_half_a_time_unit() {
    let dir = tempdir();
    let base = ["--box", "14,12,12", "-o", "q.h5", "--force"];
    let cases: [(&[&str], &str); 4] = [
        (&["--periodic", "xyz", "--target-fraction", "0.6"], "0.500"),
        (
            &[
                "--periodic",
                "xyz",
                "--target-fraction",
                "0.6",
                "--psd",
                "uniform:0.8,1.0",
            ],
            "0.100",
        ),
        (
            &[
                "--periodic",
                "xyz",
                "--target-fraction",
                "0.6",
                "--growth-steps",
                "3",
            ],
            "0.100",
        ),
        (&["--gravity", "z", "--target-fraction", "0.55"], "0.100"),
    ];
    for (extra, dt) in cases {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let out = ok(dir.path(), &args);
        let text = String::from_utf8_lossy(&out.stderr).into_owned()
            + &String::from_utf8_lossy(&out.stdout);
        let first = text
            .lines()
            .find(|l| l.starts_with("relax: iteration 0:"))
            .unwrap_or_else(|| panic!("{args:?}: no first progress line in\n{text}"));
        assert!(
            first.contains(&format!("time step {dt},")),
            "{args:?}: {first}"
        );
    }
}

#[test]
fn unconverged_relaxation_fails_without_a_file() {
    let dir = tempdir();
    let mut cmd = packgen();
    cmd.args([
        "-q",
        "--periodic",
        "xyz",
        "--box",
        "12,12,12",
        "--target-fraction",
        "0.6",
        "--max-iterations",
        "3",
        "-o",
        "u.h5",
    ]);
    let out = run_in(dir.path(), cmd);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("largest overlap"));
    assert!(!dir.path().join("u.h5").exists());
}

/// Relaxation's trace (`/diagnostics/relax`) has a row every
/// `relax::ROW_EVERY` (100) iterations and one at the end, whatever the
/// number of spheres: a 10^8 run's trace stays as small as a 10^3 one's.
#[test]
fn relaxation_trace_rows_follow_the_iterations_not_the_spheres() {
    let dir = tempdir();
    for edge in ["12,12,12", "30,30,30"] {
        let args = [
            "--box",
            edge,
            "--periodic",
            "xyz",
            "--target-fraction",
            "0.6",
            "-o",
            "t.h5",
            "--force",
        ];
        let out = ok(dir.path(), &args);
        let text = String::from_utf8_lossy(&out.stderr).into_owned();
        let last: u64 = text
            .lines()
            .filter_map(|l| l.strip_prefix("relax: iteration "))
            .filter_map(|l| l.split(':').next()?.parse().ok())
            .next_back()
            .unwrap_or_else(|| panic!("{edge}: no progress line in\n{text}"));
        let file = read(&dir.path().join("t.h5"));
        let rows = file
            .diagnostics
            .iter()
            .find(|d| d.0 == "relax")
            .map_or(0, |d| d.1.len() as u64);
        let expected = last / 100 + 1 + u64::from(!last.is_multiple_of(100));
        assert!(last > 100, "{edge}: a relaxation of {last} iterations");
        assert_eq!(rows, expected, "{edge}: {last} iterations, {rows} rows");
    }
}
