//! `packgen plan`: the dry run prints the figures of deletion and
//! relaxation scenes without writing anything, and refuses (exit 2, naming
//! the fix) what the run refuses, with the run's own message.

use crate::common::*;
use std::f64::consts::PI;
use std::path::Path;

/// The value after `key` on the plan's line for it.
fn figure<'a>(text: &'a str, key: &str) -> &'a str {
    text.lines()
        .find_map(|l| l.trim_start().strip_prefix(key))
        .unwrap_or_else(|| panic!("no line {key:?} in\n{text}"))
        .trim()
}

fn number(text: &str, key: &str) -> f64 {
    let v = figure(text, key);
    v.split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap_or_else(|_| panic!("{key}: {v}"))
}

fn plan(dir: &Path, args: &[&str]) -> std::process::Output {
    let mut cmd = packgen();
    cmd.arg("plan").args(args);
    run_in(dir, cmd)
}

#[test]
fn plan_prints_deletion_figures() {
    let dir = tempdir();
    let args = [
        "--box",
        "40,40,40",
        "--periodic",
        "xyz",
        "--algorithm",
        "1",
        "--ranks",
        "4",
        "--threads",
        "2",
        "-o",
        "never.h5",
    ];
    let out = plan(dir.path(), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(figure(&text, "planes per rank"), "5 to 5");
    assert_eq!(figure(&text, "usable ranks"), "1 to 20");
    assert!(figure(&text, "ranks").starts_with("4 x 2"), "{text}");
    let candidates = 5.0 * 64000.0 / (4.0 / 3.0 * PI);
    let per_rank = number(&text, "candidates per rank");
    assert!((per_rank / (candidates / 4.0) - 1.0).abs() < 1e-3, "{text}");
    // The fullest rank's 5 planes and 2 halo planes at 8-20 bytes per
    // candidate, and the program and libraries.
    let memory = number(&text, "peak memory per rank") - packgen::run::BASE_BYTES_PER_RANK;
    let held = per_rank * 7.0 / 5.0;
    assert!(memory > 8.0 * held && memory < 20.0 * held, "{text}");
    assert!(
        figure(&text, "peak memory per rank").contains("MB of program and libraries"),
        "{text}"
    );
    assert!(
        figure(&text, "halo per exchange").contains("2 neighbour"),
        "{text}"
    );
    assert!(number(&text, "time total") > 0.0, "{text}");
    assert!(
        figure(&text, "rounds").starts_with("not estimated"),
        "{text}"
    );
    assert!(
        !dir.path().join("never.h5").exists(),
        "plan wrote the output"
    );
}

#[test]
fn plan_prints_relaxation_figures() {
    let dir = tempdir();
    let args = [
        "--box",
        "30,30,30",
        "--target-fraction",
        "0.5",
        "--ranks",
        "2",
    ];
    let out = plan(dir.path(), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(figure(&text, "pipeline").contains("relax"), "{text}");
    let at_target = number(&text, "spheres at target");
    assert!(
        (at_target / (0.5 * 27000.0 / (4.0 / 3.0 * PI)) - 1.0).abs() < 1e-3,
        "{text}"
    );
    // Drawn: the target's spheres, a margin, and (walls) the draws that
    // would cross a wall and are dropped.
    let per_rank = number(&text, "spheres per rank");
    assert!(per_rank > at_target / 2.0 && per_rank < at_target, "{text}");
    assert!(figure(&text, "iterations").contains("200000"), "{text}");
    // One radius: the library's own figure, so the test follows the budget.
    let bytes = packgen::relax::bytes_per_sphere(true, false, true);
    assert!(
        figure(&text, "peak memory per rank").contains(&format!("{bytes:.1} bytes per sphere")),
        "{text}"
    );
}

/// 1600^3 of radius 1 at F = 5 is ~4.9e9 candidates: more rows than one
/// rank indexes, whatever the machine's memory. Plan and run refuse with
/// the same message, naming the ranks that do; on 2 ranks the rows fit.
#[test]
fn plan_refuses_rows_per_rank_like_the_run() {
    let dir = tempdir();
    let scene = ["--box", "1600,1600,1600", "--algorithm", "1"];
    let out = plan(dir.path(), &[&scene[..], &["--ranks", "1"]].concat());
    assert_eq!(out.status.code(), Some(2));
    let planned = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(planned.contains("use at least 2 ranks"), "{planned}");
    let mut cmd = packgen();
    cmd.args(scene).args(["-o", "x.h5", "-q"]);
    let ran = run_in(dir.path(), cmd);
    assert_eq!(ran.status.code(), Some(2));
    assert_eq!(planned, String::from_utf8_lossy(&ran.stderr));
    // Two ranks index the rows; with memory per rank given, the check is
    // the machine-independent memory refusal naming its fix.
    let out = plan(
        dir.path(),
        &[&scene[..], &["--ranks", "2", "--mem-per-rank", "1"]].concat(),
    );
    assert_eq!(out.status.code(), Some(2));
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(
        text.contains("GiB per rank, more than 90 % of the 1.00 GiB available; use more ranks, a smaller box or a lower insertion fraction"),
        "{text}"
    );
}

/// More ranks than cell planes: refused, naming the largest usable count.
#[test]
fn plan_refuses_more_ranks_than_planes() {
    let dir = tempdir();
    let out = plan(dir.path(), &["--box", "40,20,20", "--ranks", "21"]);
    assert_eq!(out.status.code(), Some(2));
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("use at most 20 ranks"), "{text}");
    let out = plan(dir.path(), &["--box", "40,20,20", "--ranks", "0"]);
    assert_eq!(out.status.code(), Some(2));
}

/// A deletion's peak is its store and states (7.5 bytes per candidate
/// with one radius, algorithm 1): the survivors are built after the store
/// gives up its deleted rows, not beside it (which held 9.4 bytes per
/// candidate here). The run reports its peak resident memory, and that
/// stays below what `packgen plan` said. About 9.5e6 candidates, so the
/// program's own 20 MB or so is a small part.
#[test]
fn a_deletion_peaks_at_its_store_within_the_plan() {
    let dir = tempdir();
    let scene = ["--box", "200,200,200", "--algorithm", "1"];
    let planned = plan(dir.path(), &[&scene[..], &["--ranks", "1"]].concat());
    assert!(planned.status.success());
    let planned = String::from_utf8_lossy(&planned.stdout).to_string();
    let out = ok(dir.path(), &[&scene[..], &["-o", "p.h5"]].concat());
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    let mib = number(&text, "peak memory");
    assert!(
        figure(&text, "peak memory").contains("MiB on the fullest rank"),
        "{text}"
    );
    let peak = mib * 1048576.0;
    let candidates = number(&text, "candidates");
    let per_candidate = (peak - 20e6) / candidates;
    assert!(
        (6.0..8.1).contains(&per_candidate),
        "{per_candidate} bytes per candidate:\n{text}"
    );
    assert!(
        peak < number(&planned, "peak memory per rank"),
        "{planned}\n{text}"
    );
}

/// `bytes` as a `PACKGEN_MEMORY_GIB` value.
fn node(bytes: f64) -> String {
    format!("{:.6}", bytes / 2f64.powi(30))
}

/// The peak memory per rank `packgen plan` gives a relaxing `scene` on
/// `ranks` ranks with the candidate lists and without them (where the
/// lists do not fit), asserting that the plan says which.
fn relax_peaks(dir: &Path, scene: &[&str], ranks: usize) -> (f64, f64) {
    let ranks = ranks.to_string();
    let peak = |mem: f64| {
        let mem = node(mem);
        let args = [scene, &["--ranks", &ranks, "--mem-per-rank", &mem]].concat();
        let out = plan(dir, &args);
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{ranks} ranks: {text}{err}");
        (number(&text, "peak memory per rank"), text)
    };
    let (with, text) = peak(1e12);
    assert!(!text.contains("candidate lists"), "{text}");
    let (without, text) = peak(with / 0.9 * 0.999);
    assert!(text.contains("candidate lists"), "{text}");
    assert!(without < with - 2e5, "{without} {with}");
    (with, without)
}

/// A relaxation with memory for its spheres but not for their candidate
/// lists runs without the lists (`PACKGEN_MEMORY_GIB` sets the node's
/// memory): the plan says so at the smaller figure, the run says so and
/// writes the same particles as with the lists; below that figure both
/// refuse; a `PACKGEN_MEMORY_GIB` that is not a number of GiB is refused.
/// The wide lognormal scene runs on levels of cells, whose lists are the
/// largest.
#[test]
fn a_relaxation_short_of_memory_for_lists_runs_without_them() {
    let dir = tempdir();
    let scene = wide_lognormal("2", "3,3,3");
    let (with, without) = relax_peaks(dir.path(), &scene, 1);

    let out = ok(dir.path(), &[&scene[..], &["-o", "lists.h5"]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("candidate lists off"), "{stderr}");
    let mut cmd = packgen();
    cmd.args(scene).args(["-o", "short.h5"]);
    cmd.env("PACKGEN_MEMORY_GIB", node((with + without) / 2.0 / 0.9));
    let out = run_in(dir.path(), cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("candidate lists off"), "{stderr}");
    assert!(stderr.contains("levels of cells"), "{stderr}");
    let (a, b) = (
        read(&dir.path().join("lists.h5")),
        read(&dir.path().join("short.h5")),
    );
    assert_same_particles(&a, &b, "with and without the candidate lists");

    let mut cmd = packgen();
    cmd.args(scene).args(["-o", "refused.h5"]);
    cmd.env("PACKGEN_MEMORY_GIB", node(without / 0.9 * 0.99));
    let out = run_in(dir.path(), cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--target-fraction"), "{stderr}");
    assert!(!dir.path().join("refused.h5").exists());

    for bad in ["lots", "-1", "0", "inf"] {
        let mut cmd = packgen();
        cmd.args(scene).args(["-o", "bad.h5"]);
        cmd.env("PACKGEN_MEMORY_GIB", bad);
        let out = run_in(dir.path(), cmd);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {stderr}");
        assert!(stderr.contains("PACKGEN_MEMORY_GIB"), "{bad}: {stderr}");
        assert!(!dir.path().join("bad.h5").exists());
    }
}

/// Without the candidate lists a relaxation writes the same particles on
/// 1, 2 and 3 ranks of one thread (on one node, whose memory the ranks
/// share) as one process with the lists.
#[test]
fn a_relaxation_without_lists_is_the_same_on_1_2_3_ranks() {
    let Some(mpirun) = mpirun("the rank-invariance test of a relaxation without lists") else {
        return;
    };
    let dir = tempdir();
    // A box of 6: that of 3 has too few cell planes for 3 ranks.
    let scene = wide_lognormal("2", "6,6,6");
    ok(dir.path(), &[&scene[..], &["-o", "lists.h5"]].concat());
    let reference = read(&dir.path().join("lists.h5"));
    for ranks in 1..=3 {
        let (with, without) = relax_peaks(dir.path(), &scene, ranks);
        let name = format!("short{ranks}.h5");
        let mut cmd = mpi_packgen(&mpirun, ranks);
        cmd.args(scene).args(["--threads", "1", "-o", &name]);
        cmd.env(
            "PACKGEN_MEMORY_GIB",
            node(ranks as f64 * (with + without) / 2.0 / 0.9),
        );
        let out = run_in(dir.path(), cmd);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{ranks} ranks: {stderr}");
        assert!(
            stderr.contains("candidate lists off"),
            "{ranks} ranks: {stderr}"
        );
        let file = read(&dir.path().join(&name));
        assert_eq!(file.n_ranks, ranks as u64);
        assert_same_particles(&reference, &file, &format!("{ranks} ranks without lists"));
    }
}

/// Without `--mem-per-rank` the plan divides this machine's memory (set
/// here by `PACKGEN_MEMORY_GIB`) among the planned ranks its cores hold, as
/// a run started here divides its node's memory among the ranks on it;
/// `--mem-per-rank` is taken as given.
#[test]
fn the_planned_ranks_on_this_machine_share_its_memory() {
    let dir = tempdir();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let scene = ["--box", "20,20,20", "--radius", "1"];
    for (ranks, threads) in [(1usize, 1usize), (2, 1), (4, 1), (2, 2)] {
        let (r, t) = (ranks.to_string(), threads.to_string());
        let mut cmd = packgen();
        cmd.arg("plan")
            .args(scene)
            .args(["--ranks", &r, "--threads", &t]);
        cmd.env("PACKGEN_MEMORY_GIB", "8");
        let out = run_in(dir.path(), cmd);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{ranks} x {threads}: {text}");
        let sharing = ranks.min((cores / threads).max(1));
        let per_rank = number(&text, "memory available");
        assert!(
            (per_rank - 8.0 / sharing as f64).abs() < 0.006,
            "{ranks} x {threads} on {cores} cores: {per_rank}\n{text}"
        );
        assert_eq!(text.contains("shared by"), sharing > 1, "{text}");
    }
    let out = plan(
        dir.path(),
        &[&scene[..], &["--ranks", "2", "--mem-per-rank", "3"]].concat(),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(number(&text, "memory available"), 3.0, "{text}");
    assert!(!text.contains("shared by"), "{text}");
}
