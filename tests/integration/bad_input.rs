//! Bad input: one clear line naming the option, exit status 2, no output
//! file, and never a panic.

use crate::common::*;
use std::fs;

/// Runs packgen with `args` in a fresh directory and checks the refusal.
fn refused(args: &[&str], names: &str) {
    let dir = tempdir();
    fs::write(
        dir.path().join("unknown.toml"),
        "box = [20, 20, 20]\nradiuss = 1\n",
    )
    .unwrap();
    fs::write(dir.path().join("bad_seed.toml"), "seed = \"abc\"\n").unwrap();
    let mut cmd = packgen();
    cmd.args(args).args(["-o", "out.h5"]);
    let out = run_in(dir.path(), cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{args:?}: exit status {:?}, stderr {stderr}",
        out.status.code()
    );
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: expected one line, got {stderr}");
    assert!(
        lines[0].contains(names),
        "{args:?}: '{}' does not name {names}",
        lines[0]
    );
    let left: Vec<_> = fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 2, "{args:?} left files behind: {left:?}");
}

#[test]
fn sizes_and_box() {
    refused(&["--radius", "-1"], "--radius");
    refused(&["--radius", "0"], "--radius");
    refused(&["--radius", "nan"], "--radius");
    refused(&["--box", "10,10"], "--box");
    refused(&["--box", "0,10,10"], "--box");
    refused(&["--box", "nan,10,10"], "--box");
    refused(&["--box", "-5,10,10"], "--box");
    refused(&["--box", "10,10,10", "--radius", "6"], "--box");
    refused(
        &["--box", "10,10,10", "--radius", "3", "--periodic", "x"],
        "--box",
    );
    // About 4.9e9 candidates: more rows than one rank indexes in 32 bits,
    // refused before anything is drawn.
    refused(
        &["--box", "1.6,1.6,1.6", "--radius", "0.001"],
        "number of ranks",
    );
}

#[test]
fn counts() {
    for bad in ["0", "-3", "2.5", "nan", "inf", "abc", "1e14"] {
        refused(&["--count", bad], "--count");
    }
    // A count too small for the periodic box names the sized box.
    refused(&["--count", "1", "--periodic", "x"], "--count");
}

#[test]
fn size_distributions() {
    refused(&["--psd", "normal:-10,1"], "--psd");
    refused(&["--psd", "uniform:2,1"], "--psd");
    refused(&["--psd", "uniform:0,1"], "--psd");
    refused(&["--psd", "lognormal:1"], "--psd");
    refused(&["--psd", "gamma:1,2"], "--psd");
    refused(&["--psd", "discrete:1@0,2@0"], "--psd");
    refused(&["--psd", "uniform:0.5,1", "--psd-clip", "2,3"], "--psd");
    refused(
        &["--psd", "uniform:0.5,1", "--psd-clip", "3,2"],
        "--psd-clip",
    );
    refused(&["--psd", "uniform:0.5,1", "--radius", "1"], "--radius");
}

#[test]
fn algorithm_and_fractions() {
    refused(&["--algorithm", "7"], "--algorithm");
    refused(&["--target-fraction", "0.9"], "--target-fraction");
    refused(&["--target-fraction", "-0.1"], "--target-fraction");
    refused(&["--insertion-fraction", "-1"], "--insertion-fraction");
    refused(&["--insertion-fraction", "0"], "--insertion-fraction");
    refused(&["--overlap-threshold", "-0.5"], "--overlap-threshold");
    refused(&["--min-overlaps", "0"], "--min-overlaps");
    refused(&["--periodic", "xw"], "--periodic");
    refused(&["--threads", "0"], "--threads");
}

#[test]
fn files_and_numbers() {
    refused(&["missing.toml"], "missing.toml");
    refused(&["unknown.toml"], "radiuss");
    refused(&["bad_seed.toml"], "seed");
    refused(&["--seed", "abc"], "--seed");
    refused(&["--no-such-option"], "--no-such-option");
}

/// `--mpiio-hint KEY=VALUE`: one line naming the option and the rule
/// broken (also on two ranks: `hints::a_bad_hint_on_two_ranks_is_refused_once_without_a_file`).
#[test]
fn mpiio_hints() {
    use packgen::comm::{MAX_INFO_KEY, MAX_INFO_VALUE};
    let long_key = format!("{}=1", "k".repeat(MAX_INFO_KEY + 1));
    let long_value = format!("cb_nodes={}", "1".repeat(MAX_INFO_VALUE + 1));
    let cases = [
        ("cb_nodes", "not KEY=VALUE"),
        ("=4", "empty KEY"),
        ("cb_nodes=", "empty VALUE"),
        ("cb nodes=4", "printable ASCII"),
        ("cb_nodes=\u{e9}", "printable ASCII"),
        (long_key.as_str(), "MPI_MAX_INFO_KEY"),
        (long_value.as_str(), "MPI_MAX_INFO_VAL"),
    ];
    for (hint, rule) in cases {
        refused(&["--mpiio-hint", hint], "--mpiio-hint");
        refused(&["--mpiio-hint", hint], rule);
    }
    refused(
        &["--mpiio-hint", "cb_nodes=1", "--mpiio-hint", "cb_nodes=2"],
        "given twice",
    );
}

#[test]
fn output_directory_must_exist() {
    let dir = tempdir();
    let mut cmd = packgen();
    cmd.args(["-o", "no/such/dir/out.h5"]);
    let out = run_in(dir.path(), cmd);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not exist"));
}

#[test]
fn existing_output_is_left_untouched_without_force() {
    let dir = tempdir();
    let path = dir.path().join("out.h5");
    fs::write(&path, b"precious").unwrap();
    let mut cmd = packgen();
    cmd.args(["-q", "-o", "out.h5"]);
    let out = run_in(dir.path(), cmd);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(fs::read(&path).unwrap(), b"precious");
    ok(dir.path(), &["-q", "-o", "out.h5", "--force"]);
    assert_ne!(fs::read(&path).unwrap(), b"precious");
}

#[test]
fn unreachable_target_fails_without_a_file_unless_best_effort() {
    let dir = tempdir();
    let mut cmd = packgen();
    cmd.args([
        "-q",
        "--box",
        "10,10,10",
        "--algorithm",
        "2",
        "--target-fraction",
        "0.5",
        "-o",
        "t.h5",
    ]);
    let out = run_in(dir.path(), cmd);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("0.5"));
    assert!(!dir.path().join("t.h5").exists());
    ok(
        dir.path(),
        &[
            "-q",
            "--box",
            "10,10,10",
            "--algorithm",
            "2",
            "--target-fraction",
            "0.5",
            "--best-effort",
            "-o",
            "t.h5",
        ],
    );
    let file = read(&dir.path().join("t.h5"));
    assert!(file.packing_fraction < 0.5);
    assert_eq!(file.target_fraction, Some(0.5));
}

#[test]
fn a_relaxation_too_big_for_memory_is_refused_with_its_figure() {
    // About 1.8e10 spheres: terabytes at relaxation's bytes per sphere.
    refused(
        &[
            "--box",
            "1,1,1",
            "--radius",
            "0.0002",
            "--periodic",
            "xyz",
            "--target-fraction",
            "0.6",
        ],
        "--target-fraction",
    );
    let dir = tempdir();
    let mut cmd = packgen();
    cmd.args([
        "--box",
        "1,1,1",
        "--radius",
        "0.0002",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.6",
        "-o",
        "out.h5",
    ]);
    let stderr = String::from_utf8_lossy(&run_in(dir.path(), cmd).stderr).to_string();
    assert!(
        stderr.contains("bytes per sphere") && stderr.contains("relaxing about 1.79"),
        "{stderr}"
    );
}

#[test]
fn gravity() {
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut v = vec![
            "--box",
            "16,16,40",
            "--radius",
            "1",
            "--target-fraction",
            "0.3",
        ];
        v.extend(extra);
        v
    };
    refused(&with(&["--gravity", "w"]), "--gravity");
    refused(&with(&["--gravity", "z", "--periodic", "xyz"]), "--gravity");
    refused(
        &with(&["--gravity", "z", "--algorithm", "1"]),
        "--algorithm",
    );
    refused(
        &with(&["--gravity", "z", "--growth-steps", "5"]),
        "--growth-steps",
    );
    refused(
        &with(&["--gravity", "z", "--checkpoint-every", "5"]),
        "--checkpoint-every",
    );
    refused(
        &["--box", "16,16,40", "--radius", "1", "--gravity", "z"],
        "--gravity",
    );
}
