//! The growth schedule of relaxation (issue 9): rank and thread invariance
//! of a small scene run through the schedule, the densities it reaches
//! (the five scenes, each printing its wall time beside the issue's
//! figure), the jam report and `--best-effort`, and the option's bad values.

use crate::common::*;
use std::path::Path;

/// A small periodic scene through the schedule (a few hundred spheres,
/// 0.63 with the automatic rate: the run crosses ranks' slabs while the
/// radii contract).
const SMALL: &[&str] = &[
    "--box",
    "16,10,10",
    "--periodic",
    "xyz",
    "--target-fraction",
    "0.63",
];

/// The same scene through a polydisperse schedule with walls along z.
const SMALL_POLY_WALLS: &[&str] = &[
    "--box",
    "18,10,10",
    "--periodic",
    "xy",
    "--psd",
    "uniform:0.5,1.0",
    "--target-fraction",
    "0.62",
];

/// The measured (overlapping pairs, largest overlap) of a written file.
fn overlaps(f: &packgen::write::PackingFile) -> (f64, f64) {
    let (_, rows) = f
        .diagnostics
        .iter()
        .find(|(stage, _)| stage == "measure")
        .expect("a measure row");
    (rows[0][3], rows[0][4])
}

/// Non-empty lines of an error output.
fn lines(stderr: &str) -> usize {
    stderr.lines().filter(|l| !l.trim().is_empty()).count()
}

fn growth_steps_of(file: &Path) -> String {
    let f = read(file);
    f.scene
        .lines()
        .find(|l| l.starts_with("growth_steps"))
        .unwrap_or("")
        .to_string()
}

#[test]
fn growth_is_the_same_on_1_2_3_4_ranks_and_1_2_threads() {
    for args in [SMALL, SMALL_POLY_WALLS] {
        let dir = tempdir();
        let mut base = args.to_vec();
        base.extend(["-q", "-o", "plain.h5", "--threads", "1"]);
        ok(dir.path(), &base);
        let plain = read(&dir.path().join("plain.h5"));
        assert!(plain.id.len() > 100, "{args:?}: too few spheres");
        assert!(
            overlaps(&plain).1 < 1e-6,
            "{args:?}: {:?}",
            overlaps(&plain)
        );
        let steps = growth_steps_of(&dir.path().join("plain.h5"));
        assert!(
            steps.starts_with("growth_steps = ") && steps != "growth_steps = 0",
            "{args:?}: the schedule did not run: {steps:?}"
        );
        let mut two = args.to_vec();
        two.extend(["-q", "-o", "t2.h5", "--threads", "2"]);
        ok(dir.path(), &two);
        assert_same_particles(
            &plain,
            &read(&dir.path().join("t2.h5")),
            &format!("{args:?}: 1 vs 2 threads"),
        );
        let Some(mpirun) = mpirun("the rank part of the growth invariance test") else {
            continue;
        };
        for ranks in 1..=4 {
            let name = format!("n{ranks}.h5");
            let file = packing_on_ranks(&mpirun, dir.path(), ranks, "1", args, &name);
            assert_same_particles(&plain, &file, &format!("{args:?}: 1 vs {ranks} ranks"));
        }
    }
}

/// Runs packgen, returns (exit code, stderr, elapsed seconds).
fn timed(dir: &Path, args: &[&str]) -> (Option<i32>, String, f64) {
    let mut cmd = packgen();
    cmd.args(args);
    let t = std::time::Instant::now();
    let out = run_in(dir, cmd);
    let s = t.elapsed().as_secs_f64();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into(),
        s,
    )
}

/// One of these runs at a time (the other tests still run beside them), so
/// that the printed times mean something.
static TIMED: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Reaches `target` on the scene `args`, with no overlap above 1e-6 of the
/// smaller radius and the fraction at or above the target; prints the wall
/// time beside the figure `seconds` (times are measured alone with
/// `/usr/bin/time` for the README, never asserted).
fn reaches(args: &[&str], target: f64, seconds: f64) {
    let _one = TIMED.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempdir();
    let t = target.to_string();
    let mut all = args.to_vec();
    all.extend(["--target-fraction", &t, "-q", "-o", "out.h5"]);
    let (code, stderr, elapsed) = timed(dir.path(), &all);
    assert_eq!(code, Some(0), "{all:?}: {stderr}");
    let f = read(&dir.path().join("out.h5"));
    eprintln!(
        "{all:?}: {} spheres, fraction {:.5}, {elapsed:.1} s",
        f.id.len(),
        f.packing_fraction
    );
    assert!(f.packing_fraction >= target, "{}", f.packing_fraction);
    assert!(overlaps(&f).1 < 1e-6, "{:?}", overlaps(&f));
    // The wall time is printed against the figure, never asserted
    // (the README's table gives the measured times).
    eprintln!("{all:?}: {elapsed:.1} s (issue's figure: {seconds} s)");
    if let Some(ok) = independent_check(&dir.path().join("out.h5"), "1e-6") {
        assert!(ok, "{all:?}: check_packing fails");
    }
}

const MONO_PERIODIC: &[&str] = &[
    "--box",
    "40.33,40.33,40.33",
    "--radius",
    "1",
    "--periodic",
    "xyz",
];

#[test]
fn mono_periodic_10k_reaches_0_640() {
    reaches(MONO_PERIODIC, 0.640, 10.0);
}

#[test]
fn mono_walls_10k_reaches_0_62() {
    reaches(&["--box", "40,40,40", "--radius", "1"], 0.62, 120.0);
}

#[test]
fn mono_periodic_10k_reaches_0_645() {
    reaches(MONO_PERIODIC, 0.645, 120.0);
}

#[test]
fn uniform_periodic_reaches_0_655() {
    reaches(
        &[
            "--box",
            "30,30,30",
            "--psd",
            "uniform:0.5,1.0",
            "--periodic",
            "xyz",
        ],
        0.655,
        120.0,
    );
}

#[test]
fn lognormal_periodic_reaches_0_655() {
    reaches(
        &[
            "--box",
            "30,30,30",
            "--psd",
            "lognormal:1.0,0.25",
            "--periodic",
            "xyz",
        ],
        0.655,
        120.0,
    );
}

#[test]
fn jammed_target_names_its_fraction_and_best_effort_writes_it_overlap_free() {
    let dir = tempdir();
    // 20 steps and 6000 iterations at most, so it ends quickly; 0.70 is
    // out of reach.
    let args = [
        "--box",
        "12,12,12",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.70",
        "--growth-steps",
        "20",
        "--max-iterations",
        "6000",
        "-o",
        "jam.h5",
        "-q",
    ];
    let (code, stderr, _) = timed(dir.path(), &args);
    assert_eq!(code, Some(3), "{stderr}");
    let jam: f64 = stderr
        .split("at a packing fraction of ")
        .nth(1)
        .and_then(|t| t.split(|c: char| !(c.is_ascii_digit() || c == '.')).next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no fraction in: {stderr}"));
    assert!((0.55..0.70).contains(&jam), "{jam}: {stderr}");
    assert_eq!(lines(&stderr), 1, "{stderr}");
    assert!(!dir.path().join("jam.h5").exists());
    let mut best = args.to_vec();
    best.push("--best-effort");
    ok(dir.path(), &best);
    let f = read(&dir.path().join("jam.h5"));
    assert_eq!(overlaps(&f), (0.0, 0.0));
    assert!(
        (f.packing_fraction - jam).abs() < 1e-4,
        "{} against {jam}",
        f.packing_fraction
    );
    // One radius, scaled: every sphere has the same, smaller one.
    assert!(f.radius.iter().all(|&r| r == f.radius[0] && r < 1.0));
    if let Some(ok) = independent_check(&dir.path().join("jam.h5"), "1e-9") {
        assert!(ok, "the best-effort packing fails check_packing");
    }
}

#[test]
fn final_radii_are_the_requested_bits() {
    // The same polydisperse scene without and with the schedule: the
    // schedule moves the centres, never the radii.
    let dir = tempdir();
    let base = [
        "--box",
        "14,10,10",
        "--periodic",
        "xyz",
        "--psd",
        "uniform:0.5,1.0",
        "--target-fraction",
        "0.63",
        "-q",
    ];
    let mut a = base.to_vec();
    a.extend(["--growth-steps", "0", "-o", "a.h5"]);
    let mut b = base.to_vec();
    b.extend(["--growth-steps", "30", "-o", "b.h5"]);
    ok(dir.path(), &a);
    ok(dir.path(), &b);
    let (fa, fb) = (
        read(&dir.path().join("a.h5")),
        read(&dir.path().join("b.h5")),
    );
    let by_id = |f: &packgen::write::PackingFile| {
        let mut v: Vec<(u64, u64)> =
            f.id.iter()
                .zip(&f.radius)
                .map(|(&i, r)| (i, r.to_bits()))
                .collect();
        v.sort_unstable();
        v
    };
    assert_eq!(by_id(&fa), by_id(&fb));
    assert!(fa.position != fb.position, "the schedule did not run");
}

#[test]
fn bad_growth_steps_exit_2_naming_the_option() {
    for bad in ["-1", "1000001", "x"] {
        let dir = tempdir();
        let (code, stderr, _) = timed(
            dir.path(),
            &[
                "--target-fraction",
                "0.64",
                "--growth-steps",
                bad,
                "-o",
                "x.h5",
            ],
        );
        assert_eq!(code, Some(2), "{bad}: {stderr}");
        assert!(stderr.contains("--growth-steps"), "{bad}: {stderr}");
        assert_eq!(lines(&stderr), 1, "{bad}: {stderr}");
        assert!(!dir.path().join("x.h5").exists());
    }
}

#[test]
fn help_documents_the_growth_rate_and_its_range() {
    let out = packgen().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(help.contains("--growth-steps"), "{help}");
    assert!(help.contains("[0, 1000000]"), "{help}");
}
