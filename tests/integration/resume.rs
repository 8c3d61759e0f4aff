//! Checkpoint and resume of the relaxation (`--checkpoint-every SECONDS`,
//! `packgen resume CHECKPOINT`, `--resume`): a run killed after a
//! checkpoint (by the fault injection `PACKGEN_FAIL_AT=RANK:relax-iteration-K`,
//! or by SIGKILL) and resumed, on the same or another number of ranks,
//! writes the same bits as an uninterrupted run, and the same trace apart
//! from the wall times; a checkpoint of another scene is refused naming the
//! key (exit 2); a damaged checkpoint is refused in one line, never with a
//! panic. No verdict depends on timing: an interval of a microsecond
//! checkpoints after every iteration (each takes longer than that), so the
//! run killed at iteration K left the checkpoint of iteration K.

use crate::common::*;
use packgen::write::PackingFile;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A growth schedule (10 steps, shaken, then the tight descent) in a
/// periodic box: about 300 spheres, converged after 1 082 iterations
/// (iteration 351 is in a growth step, 1000 in the final descent, both
/// between re-bins; the shaken steps re-bin about every other iteration).
const GROWTH: &[&str] = &[
    "--box",
    "14,12,12",
    "--periodic",
    "xyz",
    "--target-fraction",
    "0.63",
    "--growth-steps",
    "10",
    "--best-effort",
    "--max-iterations",
    "1500",
];

/// A quench with walls and a size distribution (radii per sphere).
const POLY_WALLS: &[&str] = &[
    "--box",
    "20,12,12",
    "--periodic",
    "y",
    "--psd",
    "uniform:0.5,1.0",
    "--target-fraction",
    "0.55",
    "--seed",
    "5",
];

/// A checkpoint after every iteration (see the module's note).
pub(crate) const EVERY_ITERATION: &str = "0.000001";

pub(crate) fn run(dir: &Path, mut cmd: Command) -> Output {
    cmd.env(NO_LOCKING.0, NO_LOCKING.1);
    run_in(dir, cmd)
}

/// packgen `scene` plus `extra` on one process.
pub(crate) fn plain(scene: &[&str], extra: &[&str]) -> Command {
    let mut cmd = packgen();
    cmd.args(scene).args(extra).arg("-q");
    cmd
}

/// `packgen resume CHECKPOINT` plus `extra`, on `n` ranks (one process for 1).
pub(crate) fn resume_cmd(mpirun: Option<&Path>, n: usize, ckpt: &str, extra: &[&str]) -> Command {
    let mut cmd = match mpirun.filter(|_| n > 1) {
        Some(m) => mpi_packgen(m, n),
        None => packgen(),
    };
    cmd.args(["resume", ckpt]).args(extra).arg("-q");
    cmd
}

/// The iteration a checkpoint was taken at and that of the re-bin before it.
fn checkpoint_iterations(path: &Path) -> (u64, u64) {
    let f = open_h5(path, false);
    let value = |name: &str| f.attr(name).unwrap().read_scalar::<u64>().unwrap();
    (value("state_iteration"), value("state_last_rebin"))
}

/// Asserts that the checkpoint at `path` was taken at iteration `k`, and
/// between re-bins (its binning lags behind its centres).
fn assert_between_rebins(path: &Path, k: u64, what: &str) {
    let (iteration, last_rebin) = checkpoint_iterations(path);
    assert_eq!(iteration, k, "{what}: checkpoint iteration");
    assert!(last_rebin < k, "{what}: the checkpoint is at a re-bin");
}

/// The same under `mpirun -n ranks`.
pub(crate) fn ranks(mpirun: &Path, n: usize, scene: &[&str], extra: &[&str]) -> Command {
    let mut cmd = mpi_packgen(mpirun, n);
    cmd.args(scene).args(extra).arg("-q");
    cmd
}

/// Runs `cmd` expecting the injected failure (exit 1) and a checkpoint left.
pub(crate) fn killed(dir: &Path, cmd: Command, ckpt: &str, what: &str) {
    let out = run(dir, cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{what}: {stderr}");
    assert!(stderr.contains("injected failure"), "{what}: {stderr}");
    assert!(dir.join(ckpt).is_file(), "{what}: no checkpoint left");
    assert!(!dir.join("r.h5").exists(), "{what}: an output appeared");
}

/// Runs `cmd` (a resume) expecting success; returns the file, after
/// checking that the checkpoint is gone.
pub(crate) fn resumed(dir: &Path, cmd: Command, out: &str, ckpt: &str, what: &str) -> PackingFile {
    let o = run(dir, cmd);
    assert!(
        o.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!dir.join(ckpt).exists(), "{what}: the checkpoint was kept");
    read(&dir.join(out))
}

#[test]
fn a_killed_run_resumes_to_the_bits_of_an_uninterrupted_one() {
    let dir = tempdir();
    let d = dir.path();
    ok(d, &[GROWTH, &["-q", "-o", "plain.h5"]].concat());
    let reference = read(&d.join("plain.h5"));
    // Killed in a growth step and in the final descent, between re-bins;
    // resumed with `--resume` (the scene again) and with `packgen resume`
    // (the checkpoint alone), on one process.
    for k in [351, 1000] {
        for alone in [false, true] {
            let what = format!("killed at iteration {k}, resumed alone: {alone}");
            let every = ["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION];
            let mut cmd = plain(GROWTH, &every);
            cmd.env("PACKGEN_FAIL_AT", format!("0:relax-iteration-{k}"));
            killed(d, cmd, "r.h5.ckpt", &what);
            assert_between_rebins(&d.join("r.h5.ckpt"), k, &what);
            let cmd = if alone {
                resume_cmd(None, 1, "r.h5.ckpt", &[])
            } else {
                plain(GROWTH, &["-o", "r.h5", "--resume"])
            };
            let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", &what);
            assert_same_run(&reference, &file, &what);
            std::fs::remove_file(d.join("r.h5")).unwrap();
        }
    }
    // Checkpoints after every iteration change nothing either, and go once
    // the file is there.
    let cmd = plain(
        GROWTH,
        &["-o", "c.h5", "--checkpoint-every", EVERY_ITERATION],
    );
    let file = resumed(d, cmd, "c.h5", "c.h5.ckpt", "checkpointing run");
    assert_same_run(&reference, &file, "checkpointing run");
}

/// `packgen resume` takes another output and checkpoint file: the run
/// checkpoints there (at the interval the checkpoint recorded), and the
/// checkpoint it resumed from goes once the packing is written.
#[test]
fn packgen_resume_takes_another_output_and_checkpoint_file() {
    let dir = tempdir();
    let d = dir.path();
    ok(d, &[GROWTH, &["-q", "-o", "plain.h5"]].concat());
    let mut cmd = plain(
        GROWTH,
        &["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION],
    );
    cmd.env("PACKGEN_FAIL_AT", "0:relax-iteration-400");
    killed(d, cmd, "r.h5.ckpt", "first run");
    // Killed again at 700, checkpointing into other.ckpt.
    let mut cmd = resume_cmd(
        None,
        1,
        "r.h5.ckpt",
        &["-o", "o.h5", "--checkpoint", "other.ckpt"],
    );
    cmd.env("PACKGEN_FAIL_AT", "0:relax-iteration-700");
    let out = run(d, cmd);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_between_rebins(&d.join("other.ckpt"), 700, "second run");
    let cmd = resume_cmd(
        None,
        1,
        "other.ckpt",
        &["-o", "o.h5", "--checkpoint-every", "0"],
    );
    let file = resumed(d, cmd, "o.h5", "other.ckpt", "third run");
    assert_same_run(&read(&d.join("plain.h5")), &file, "resumed twice");
    assert!(!d.join("r.h5").exists());
}

#[test]
fn a_checkpoint_resumes_on_another_number_of_ranks() {
    let Some(mpirun) = mpirun("resume on another number of ranks") else {
        return;
    };
    // (scene, iteration killed at, between re-bins): the quench converges
    // after about 105 iterations.
    for (scene, kill) in [(GROWTH, 351), (POLY_WALLS, 90)] {
        let dir = tempdir();
        let d = dir.path();
        ok(d, &[scene, &["-q", "-o", "plain.h5"]].concat());
        let reference = read(&d.join("plain.h5"));
        // Written by 3 ranks (rank 1 fails), resumed by `packgen resume` on
        // 1 and on 2, and by `--resume` on 2; written by 1 process, resumed
        // on 3.
        // (writers, failing rank, [(readers, by `packgen resume`)])
        type Case = (usize, usize, &'static [(usize, bool)]);
        let cases: [Case; 2] = [
            (3, 1, &[(1, true), (2, true), (2, false)]),
            (1, 0, &[(3, true)]),
        ];
        for (writers, failing, readers) in cases {
            for &(n, alone) in readers {
                let what =
                    format!("{scene:?}: written on {writers}, resumed on {n} (alone: {alone})");
                let extra = ["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION];
                let mut cmd = if writers == 1 {
                    plain(scene, &extra)
                } else {
                    ranks(&mpirun, writers, scene, &extra)
                };
                cmd.env(
                    "PACKGEN_FAIL_AT",
                    format!("{failing}:relax-iteration-{kill}"),
                );
                killed(d, cmd, "r.h5.ckpt", &what);
                assert_between_rebins(&d.join("r.h5.ckpt"), kill, &what);
                std::fs::copy(d.join("r.h5.ckpt"), d.join(format!("w{writers}.ckpt"))).unwrap();
                let cmd = match (alone, n) {
                    (true, _) => resume_cmd(Some(&mpirun), n, "r.h5.ckpt", &[]),
                    (false, 1) => plain(scene, &["-o", "r.h5", "--resume"]),
                    (false, _) => ranks(&mpirun, n, scene, &["-o", "r.h5", "--resume"]),
                };
                let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", &what);
                assert_same_run(&reference, &file, &what);
                std::fs::remove_file(d.join("r.h5")).unwrap();
            }
        }
        // The checkpoints themselves do not depend on the rank count.
        assert_eq!(
            checkpoint_columns(&d.join("w1.ckpt")),
            checkpoint_columns(&d.join("w3.ckpt")),
            "{scene:?}: checkpoints of 1 and 3 ranks"
        );
    }
}

/// The bits of a checkpoint's particle columns and plane and cell counts.
fn checkpoint_columns(path: &Path) -> Vec<Vec<u64>> {
    let f = open_h5(path, false);
    let mut out = Vec::new();
    for name in ["position", "radius"] {
        if let Ok(ds) = f.dataset(&format!("particles/{name}")) {
            out.push(
                ds.read_raw::<f64>()
                    .unwrap()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect(),
            );
        }
    }
    let ds = f.dataset("particles/velocity").unwrap();
    let v = ds.read_raw::<f32>().unwrap();
    out.push(v.iter().map(|v| u64::from(v.to_bits())).collect());
    let cells = f.dataset("particles/cell_count").unwrap();
    let cells = cells.read_raw::<u32>().unwrap();
    out.push(cells.iter().map(|&c| u64::from(c)).collect());
    for name in ["id", "plane_count"] {
        out.push(
            f.dataset(&format!("particles/{name}"))
                .unwrap()
                .read_raw::<u64>()
                .unwrap(),
        );
    }
    out
}

/// A run killed with SIGKILL (no chance to clean up) once its first
/// checkpoint is on disk resumes to the same bits. The scene runs for about
/// 0.8 s on idle cores: one of 0.2 s (box 30) could end right after its
/// first checkpoint, before the kill.
#[test]
fn a_run_killed_with_sigkill_resumes_to_the_same_bits() {
    let scene = [
        "--box",
        "50,50,50",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.62",
    ];
    killed_with_sigkill_after_the_first_checkpoint(&scene);
}

/// Runs `scene` with `--checkpoint-every 0.2`, kills it with SIGKILL once
/// its first checkpoint is on disk, resumes it with `packgen resume`, and
/// asserts the result is the uninterrupted run's.
pub(crate) fn killed_with_sigkill_after_the_first_checkpoint(scene: &[&str]) {
    let dir = tempdir();
    let d = dir.path();
    ok(d, &[scene, &["-q", "-o", "plain.h5"]].concat());
    let mut cmd = plain(scene, &["-o", "r.h5", "--checkpoint-every", "0.2"]);
    let mut child = cmd
        .current_dir(d)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starts");
    let start = Instant::now();
    while !d.join("r.h5.ckpt").exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before its first checkpoint"
        );
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run finished before it was killed");
    assert!(!d.join("r.h5").exists());
    let cmd = resume_cmd(None, 1, "r.h5.ckpt", &[]);
    let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", "SIGKILL");
    assert_same_run(&read(&d.join("plain.h5")), &file, "SIGKILL");
}

/// Writes a checkpoint of `GROWTH` to `dir/r.h5.ckpt` (the run is killed).
fn checkpoint_of_growth(dir: &Path) {
    let mut cmd = plain(
        GROWTH,
        &["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION],
    );
    cmd.env("PACKGEN_FAIL_AT", "0:relax-iteration-150");
    killed(dir, cmd, "r.h5.ckpt", "writing a checkpoint");
}

/// Asserts one error line containing every one of `names`, exit `code`,
/// no panic and no output.
pub(crate) fn refused(dir: &Path, out: &Output, code: i32, names: &[&str], what: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{what}: {stderr}");
    assert!(!stderr.contains("panicked"), "{what}: {stderr}");
    assert!(!stderr.contains("internal error"), "{what}: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: {stderr}");
    for name in names {
        assert!(
            lines[0].contains(name),
            "{what}: no {name:?} in {}",
            lines[0]
        );
    }
    assert!(!dir.join("r.h5").exists(), "{what}: an output appeared");
}

#[test]
fn a_checkpoint_of_another_scene_is_refused_naming_the_key() {
    let dir = tempdir();
    let d = dir.path();
    checkpoint_of_growth(d);
    let changes: [(&str, &str, &str); 4] = [
        ("--seed", "2", "seed (--seed)"),
        ("--overlap-tolerance", "1e-5", "overlap_tolerance"),
        ("--growth-steps", "11", "growth_steps (--growth-steps)"),
        ("--periodic", "xy", "periodic (--periodic)"),
    ];
    for (option, value, key) in changes {
        let what = format!("resume with {option} {value}");
        // GROWTH with the option's value replaced (or added).
        let mut args: Vec<&str> = GROWTH.to_vec();
        match args.iter().position(|a| *a == option) {
            Some(k) => args[k + 1] = value,
            None => args.extend([option, value]),
        }
        let mut cmd = packgen();
        cmd.args(&args).args(["-q", "-o", "r.h5", "--resume"]);
        let out = run(d, cmd);
        refused(d, &out, 2, &[key, "checkpoint"], &what);
        assert!(d.join("r.h5.ckpt").is_file(), "{what}: checkpoint removed");
    }
    // Another output path and interval are fine.
    let cmd = plain(
        GROWTH,
        &["-o", "other.h5", "--checkpoint", "r.h5.ckpt", "--resume"],
    );
    let out = run(d, cmd);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_damaged_or_missing_checkpoint_is_refused_in_one_line() {
    let dir = tempdir();
    let d = dir.path();
    checkpoint_of_growth(d);
    let good = std::fs::read(d.join("r.h5.ckpt")).unwrap();
    let garbage: Vec<u8> = (0..4096u32).map(|k| (k * 7919 % 251) as u8).collect();
    let damaged: [(&str, Vec<u8>); 4] = [
        ("truncated to half", good[..good.len() / 2].to_vec()),
        ("truncated to 1 KiB", good[..1024].to_vec()),
        ("empty", Vec::new()),
        ("not HDF5", garbage),
    ];
    for (what, bytes) in damaged {
        std::fs::write(d.join("r.h5.ckpt"), &bytes).unwrap();
        let out = run(d, plain(GROWTH, &["-o", "r.h5", "--resume"]));
        refused(d, &out, 2, &["r.h5.ckpt", "checkpoint"], what);
        let out = run(d, resume_cmd(None, 1, "r.h5.ckpt", &["-o", "r.h5"]));
        refused(
            d,
            &out,
            2,
            &["r.h5.ckpt", "checkpoint"],
            &format!("resume: {what}"),
        );
    }
    // Cell counts that do not add up to a plane's rows, and counts that
    // add up but bin centres far from their cells.
    type Recount = (&'static str, fn(&mut [u32]), &'static str);
    let recount: [Recount; 2] = [
        ("cell counts off by one", |c| c[0] += 1, "do not add up"),
        (
            "cells shuffled within their planes",
            |c| c.reverse(),
            "not near the cells",
        ),
    ];
    for (what, change, message) in recount {
        std::fs::write(d.join("r.h5.ckpt"), &good).unwrap();
        {
            let f = open_h5(d.join("r.h5.ckpt"), true);
            let ds = f.dataset("particles/cell_count").unwrap();
            let mut counts = ds.read_raw::<u32>().unwrap();
            let planes = f.dataset("particles/plane_count").unwrap().shape()[0];
            if what.contains("shuffled") {
                // Reverse each plane's cells: the plane sums stay.
                let per_plane = counts.len() / planes;
                for plane in counts.chunks_mut(per_plane) {
                    change(plane);
                }
            } else {
                change(&mut counts);
            }
            ds.write_raw(&counts).unwrap();
        }
        let out = run(d, resume_cmd(None, 1, "r.h5.ckpt", &["-o", "r.h5"]));
        refused(
            d,
            &out,
            2,
            &["r.h5.ckpt", "not a usable packgen checkpoint", message],
            what,
        );
    }
    std::fs::write(d.join("r.h5.ckpt"), &good).unwrap();
    // A packing file is not a checkpoint.
    ok(d, &[GROWTH, &["-q", "-o", "p.h5"]].concat());
    let out = run(
        d,
        plain(GROWTH, &["-o", "r.h5", "--checkpoint", "p.h5", "--resume"]),
    );
    refused(d, &out, 2, &["p.h5", "checkpoint"], "a packing file");
    let out = run(d, resume_cmd(None, 1, "p.h5", &["-o", "r.h5"]));
    refused(
        d,
        &out,
        2,
        &["p.h5", "checkpoint"],
        "resume: a packing file",
    );
    std::fs::remove_file(d.join("r.h5.ckpt")).unwrap();
    let out = run(d, plain(GROWTH, &["-o", "r.h5", "--resume"]));
    refused(d, &out, 2, &["no checkpoint"], "missing");
    for path in ["r.h5.ckpt", ".", "no/such/dir/c.ckpt"] {
        let out = run(d, resume_cmd(None, 1, path, &["-o", "r.h5"]));
        refused(
            d,
            &out,
            2,
            &["no checkpoint", path],
            &format!("resume {path}"),
        );
    }
    // On several ranks too: one line (rank 0's), exit 2, for every rank.
    if let Some(mpirun) = mpirun("packgen resume of a missing checkpoint on 2 ranks") {
        let out = run(
            d,
            resume_cmd(Some(&mpirun), 2, "r.h5.ckpt", &["-o", "r.h5"]),
        );
        // (mpirun adds its own lines.)
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        let ours: Vec<&str> = stderr
            .lines()
            .filter(|l| l.starts_with("packgen"))
            .collect();
        assert_eq!(ours.len(), 1, "{stderr}");
        assert!(ours[0].contains("no checkpoint") && ours[0].contains("r.h5.ckpt"));
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn checkpoint_options_are_checked() {
    let dir = tempdir();
    let d = dir.path();
    let cases: [(&[&str], &str); 9] = [
        (&["--checkpoint-every", "-1"], "--checkpoint-every"),
        (&["--checkpoint-every", "-0.5"], "[0, 1e9]"),
        (&["--checkpoint-every", "2000000000"], "[0, 1e9]"),
        (&["--checkpoint-every", "abc"], "[0, 1e9]"),
        (&["--checkpoint-every", "nan"], "[0, 1e9]"),
        (&["--checkpoint-every", "inf"], "[0, 1e9]"),
        (&["--checkpoint-every", ""], "--checkpoint-every"),
        (
            &["--checkpoint-every", "10", "--checkpoint", "r.h5"],
            "--checkpoint",
        ),
        (
            &["--checkpoint-every", "10", "--checkpoint", "no/such/dir/c"],
            "--checkpoint",
        ),
    ];
    for (args, names) in cases {
        let out = run(d, plain(GROWTH, &[args, &["-o", "r.h5"]].concat()));
        refused(d, &out, 2, &[names], &format!("{args:?}"));
    }
    // `packgen resume` checks its options before it reads the checkpoint,
    // and refuses to overwrite an output.
    checkpoint_of_growth(d);
    for (args, names) in [
        (&["--checkpoint-every", "-2"][..], "[0, 1e9]"),
        (&["--checkpoint-every", "x"], "[0, 1e9]"),
        (&["--threads", "0"], "--threads"),
        (&["--checkpoint", "r.h5"], "--checkpoint"),
        (&["--seed", "2"], "--seed"),
    ] {
        let out = run(
            d,
            resume_cmd(None, 1, "r.h5.ckpt", &[args, &["-o", "r.h5"]].concat()),
        );
        refused(d, &out, 2, &[names], &format!("resume {args:?}"));
    }
    std::fs::write(d.join("r.h5"), b"an earlier file").unwrap();
    let out = run(d, resume_cmd(None, 1, "r.h5.ckpt", &["-o", "r.h5"]));
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read(d.join("r.h5")).unwrap(), b"an earlier file");
    std::fs::remove_file(d.join("r.h5")).unwrap();
    // A deletion's scene given a relaxation's checkpoint: refused naming
    // the first key that differs.
    let mut cmd = packgen();
    cmd.args(["--algorithm", "1", "-q", "-o", "r.h5", "--resume"]);
    let out = run(d, cmd);
    let names = ["r.h5.ckpt", "differs from the checkpoint"];
    refused(d, &out, 2, &names, "a deletion scene");
}

/// Another packgen version may compute other bits: its checkpoint is refused.
#[test]
fn a_checkpoint_of_another_version_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    checkpoint_of_growth(d);
    {
        let f = open_h5(d.join("r.h5.ckpt"), true);
        replace_text_attr(&f, "packgen_version", "0.0.0-other");
    }
    let out = run(d, plain(GROWTH, &["-o", "r.h5", "--resume"]));
    refused(
        d,
        &out,
        2,
        &["packgen 0.0.0-other", "r.h5.ckpt"],
        "another version",
    );
}
