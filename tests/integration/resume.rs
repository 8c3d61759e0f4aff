//! Checkpoint and resume of the relaxation (`--checkpoint-every N`,
//! `--resume`): a run killed after a checkpoint (by the fault injection
//! `PACKGEN_FAIL_AT=RANK:relax-iteration-K`, or by SIGKILL) and resumed,
//! on the same or another number of ranks, writes the same bits as an
//! uninterrupted run, and the same trace apart from the wall times; a
//! checkpoint of another scene is refused naming the key (exit 2); a
//! damaged checkpoint is refused in one line, never with a panic.

use crate::common::*;
use packgen::write::PackingFile;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A growth schedule (10 steps, then the tight descent) in a periodic box:
/// about 290 spheres, converged after about 970 iterations, checkpoints
/// at every 100 land in growth steps and in the final descent.
const GROWTH: &[&str] = &[
    "--box",
    "14,12,12",
    "--periodic",
    "xyz",
    "--target-fraction",
    "0.64",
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

fn run(dir: &Path, mut cmd: Command) -> Output {
    cmd.env(NO_LOCKING.0, NO_LOCKING.1);
    run_in(dir, cmd)
}

/// packgen `scene` plus `extra` on one process.
fn plain(scene: &[&str], extra: &[&str]) -> Command {
    let mut cmd = packgen();
    cmd.args(scene).args(extra).arg("-q");
    cmd
}

/// The same under `mpirun -n ranks`.
fn ranks(mpirun: &Path, n: usize, scene: &[&str], extra: &[&str]) -> Command {
    let mut cmd = mpi_packgen(mpirun, n);
    cmd.args(scene).args(extra).arg("-q");
    cmd
}

/// Asserts the same particles and the same trace rows but for their times.
fn assert_same_run(a: &PackingFile, b: &PackingFile, what: &str) {
    assert_same_particles(a, b, what);
    let names = |f: &PackingFile| {
        f.diagnostics
            .iter()
            .map(|d| d.0.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(names(a), names(b), "{what}: stages");
    for ((name, x), (_, y)) in a.diagnostics.iter().zip(&b.diagnostics) {
        assert_eq!(x.len(), y.len(), "{what}: rows of {name}");
        for (k, (r, s)) in x.iter().zip(y).enumerate() {
            let bits = |r: &[f64; 6]| r[1..].iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(r), bits(s), "{what}: {name} row {k}");
        }
    }
}

/// Runs `cmd` expecting the injected failure (exit 1) and a checkpoint left.
fn killed(dir: &Path, cmd: Command, ckpt: &str, what: &str) {
    let out = run(dir, cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{what}: {stderr}");
    assert!(stderr.contains("injected failure"), "{what}: {stderr}");
    assert!(dir.join(ckpt).is_file(), "{what}: no checkpoint left");
    assert!(!dir.join("r.h5").exists(), "{what}: an output appeared");
}

/// Runs `cmd` (a resume) expecting success; returns the file, after
/// checking that the checkpoint is gone.
fn resumed(dir: &Path, cmd: Command, out: &str, ckpt: &str, what: &str) -> PackingFile {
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
    // Killed in a growth step (checkpoint near 300) and in the final
    // descent (near 830); each resumed on one process.
    for k in [350, 850] {
        let what = format!("killed at iteration {k}");
        let mut cmd = plain(GROWTH, &["-o", "r.h5", "--checkpoint-every", "100"]);
        cmd.env("PACKGEN_FAIL_AT", format!("0:relax-iteration-{k}"));
        killed(d, cmd, "r.h5.ckpt", &what);
        let cmd = plain(GROWTH, &["-o", "r.h5", "--resume"]);
        let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", &what);
        assert_same_run(&reference, &file, &what);
        std::fs::remove_file(d.join("r.h5")).unwrap();
    }
    // Checkpoints alone change nothing either, and go once the file is there.
    let cmd = plain(GROWTH, &["-o", "c.h5", "--checkpoint-every", "100"]);
    let file = resumed(d, cmd, "c.h5", "c.h5.ckpt", "checkpointing run");
    assert_same_run(&reference, &file, "checkpointing run");
}

#[test]
fn a_checkpoint_resumes_on_another_number_of_ranks() {
    let Some(mpirun) = mpirun("resume on another number of ranks") else {
        return;
    };
    // (scene, checkpoint interval, iteration killed at): the quench
    // converges after about 105 iterations.
    for (scene, every, kill) in [(GROWTH, "100", 350), (POLY_WALLS, "25", 90)] {
        let dir = tempdir();
        let d = dir.path();
        ok(d, &[scene, &["-q", "-o", "plain.h5"]].concat());
        let reference = read(&d.join("plain.h5"));
        // Written by 3 ranks (rank 1 fails), resumed on 1 and on 2; written
        // by 1 process, resumed on 3.
        let cases: [(usize, usize, &[usize]); 2] = [(3, 1, &[1, 2]), (1, 0, &[3])];
        for (writers, failing, readers) in cases {
            for &n in readers {
                let what = format!("{scene:?}: written on {writers}, resumed on {n}");
                let extra = ["-o", "r.h5", "--checkpoint-every", every];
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
                std::fs::copy(d.join("r.h5.ckpt"), d.join(format!("w{writers}.ckpt"))).unwrap();
                let extra = ["-o", "r.h5", "--resume"];
                let cmd = if n == 1 {
                    plain(scene, &extra)
                } else {
                    ranks(&mpirun, n, scene, &extra)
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

/// The bits of a checkpoint's particle columns and plane counts.
fn checkpoint_columns(path: &Path) -> Vec<Vec<u64>> {
    let f = hdf5::File::open(path).unwrap();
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
/// checkpoint is on disk resumes to the same bits.
#[test]
fn a_run_killed_with_sigkill_resumes_to_the_same_bits() {
    let scene = [
        "--box",
        "30,30,30",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.62",
    ];
    let dir = tempdir();
    let d = dir.path();
    ok(d, &[&scene[..], &["-q", "-o", "plain.h5"]].concat());
    let mut cmd = plain(&scene, &["-o", "r.h5", "--checkpoint-every", "50"]);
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
    let cmd = plain(&scene, &["-o", "r.h5", "--resume"]);
    let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", "SIGKILL");
    assert_same_run(&read(&d.join("plain.h5")), &file, "SIGKILL");
}

/// Writes a checkpoint of `GROWTH` to `dir/r.h5.ckpt` (the run is killed).
fn checkpoint_of_growth(dir: &Path) {
    let mut cmd = plain(GROWTH, &["-o", "r.h5", "--checkpoint-every", "100"]);
    cmd.env("PACKGEN_FAIL_AT", "0:relax-iteration-150");
    killed(dir, cmd, "r.h5.ckpt", "writing a checkpoint");
}

/// Asserts one error line containing every one of `names`, exit `code`,
/// no panic and no output.
fn refused(dir: &Path, out: &Output, code: i32, names: &[&str], what: &str) {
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
    }
    // A packing file is not a checkpoint.
    ok(d, &[GROWTH, &["-q", "-o", "p.h5"]].concat());
    let out = run(
        d,
        plain(GROWTH, &["-o", "r.h5", "--checkpoint", "p.h5", "--resume"]),
    );
    refused(d, &out, 2, &["p.h5", "checkpoint"], "a packing file");
    std::fs::remove_file(d.join("r.h5.ckpt")).unwrap();
    let out = run(d, plain(GROWTH, &["-o", "r.h5", "--resume"]));
    refused(d, &out, 2, &["no checkpoint"], "missing");
}

#[test]
fn checkpoint_options_are_checked() {
    let dir = tempdir();
    let d = dir.path();
    let cases: [(&[&str], &str); 4] = [
        (&["--checkpoint-every", "-1"], "--checkpoint-every"),
        (&["--checkpoint-every", "2000000000"], "--checkpoint-every"),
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
    let mut cmd = packgen();
    cmd.args(["--algorithm", "1", "-q", "-o", "r.h5", "--resume"]);
    let out = run(d, cmd);
    refused(d, &out, 2, &["--resume", "relaxation"], "a deletion scene");
}

/// Another packgen version may compute other bits: its checkpoint is refused.
#[test]
fn a_checkpoint_of_another_version_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    checkpoint_of_growth(d);
    {
        let f = hdf5::File::open_rw(d.join("r.h5.ckpt")).unwrap();
        f.delete_attr("packgen_version").unwrap();
        let v: hdf5::types::VarLenUnicode = "0.0.0-other".parse().unwrap();
        f.new_attr::<hdf5::types::VarLenUnicode>()
            .shape(())
            .create("packgen_version")
            .unwrap()
            .write_scalar(&v)
            .unwrap();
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
