//! Checkpoint and resume of a deletion (`--checkpoint-every SECONDS` with
//! algorithm 1, 2 or priority; `packgen resume CHECKPOINT`, `--resume`): a
//! run killed after the checkpoint of round K (by the fault injection
//! `PACKGEN_FAIL_AT=RANK:delete-round-K`) and resumed, on the same or
//! another number of ranks, writes the same bits and the same trace
//! (apart from the wall times) as an uninterrupted run (and so does one
//! killed with SIGKILL once its first checkpoint is on disk), including the
//! stages after the deletion (refill; relaxation when the scene named no
//! algorithm and deletion falls short of its target). The checkpoint
//! itself does not depend on the rank count. A checkpoint of another
//! scene, or one whose states are damaged, is refused in one line with
//! exit 2. As for the relaxation (`resume.rs`), an interval of a
//! microsecond checkpoints after every round.

use crate::common::*;
use crate::resume::{
    killed, killed_with_sigkill_after_the_first_checkpoint, plain, ranks, refused, resume_cmd,
    resumed, run, EVERY_ITERATION,
};
use packgen::write::PackingFile;
use std::path::Path;

/// One radius, walls.
const MONO: &[&str] = &["--box", "16,12,12"];

/// A size distribution wide enough for the conflict search on levels of
/// cells, periodic in x and z.
const LOGNORMAL: &[&str] = &[
    "--box",
    "24,10,12",
    "--periodic",
    "xz",
    "--psd",
    "lognormal:0.4,0.4",
    "--seed",
    "3",
];

/// No algorithm named and a target algorithm 2 falls short of (0.25 in
/// this box): the run goes on to relaxation.
const SHORT_OF_TARGET: &[&str] = &["--box", "12,12,12", "--target-fraction", "0.3"];

/// (what, scene, algorithm options, round killed after)
type Case = (
    &'static str,
    &'static [&'static str],
    &'static [&'static str],
    u64,
);

const CASES: [Case; 6] = [
    ("algorithm 1", MONO, &["--algorithm", "1"], 1),
    (
        "algorithm 1 with refill",
        MONO,
        &["--algorithm", "1", "--refill", "20"],
        1,
    ),
    ("algorithm 2", MONO, &["--algorithm", "2"], 40),
    ("algorithm 1, levels", LOGNORMAL, &["--algorithm", "1"], 1),
    (
        "priority",
        &["--box", "12,12,12"],
        &["--algorithm", "priority"],
        2,
    ),
    (
        "short of the target, then relaxation",
        SHORT_OF_TARGET,
        &[],
        5,
    ),
];

/// The scene of a case.
fn scene_of(case: &Case) -> Vec<&'static str> {
    [case.1, case.2].concat()
}

/// A directory, the scene of `case` and its uninterrupted run's packing.
fn uninterrupted(case: &Case) -> (tempfile::TempDir, Vec<&'static str>, PackingFile) {
    let scene = scene_of(case);
    let dir = tempdir();
    ok(
        dir.path(),
        &[&scene[..], &["-q", "-o", "plain.h5"]].concat(),
    );
    let reference = read(&dir.path().join("plain.h5"));
    (dir, scene, reference)
}

#[test]
fn a_killed_deletion_resumes_to_the_bits_of_an_uninterrupted_one() {
    for case in &CASES {
        let (what, _, _, k) = *case;
        let (dir, scene, reference) = uninterrupted(case);
        let d = dir.path();
        // Resumed with `packgen resume` (the checkpoint alone) and with
        // `--resume` (the scene again).
        for alone in [true, false] {
            let what = format!("{what}: killed after round {k}, resumed alone: {alone}");
            let every = ["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION];
            let mut cmd = plain(&scene, &every);
            cmd.env("PACKGEN_FAIL_AT", format!("0:delete-round-{k}"));
            killed(d, cmd, "r.h5.ckpt", &what);
            assert_eq!(rounds_of(&d.join("r.h5.ckpt")), k, "{what}");
            let cmd = if alone {
                resume_cmd(None, 1, "r.h5.ckpt", &[])
            } else {
                plain(&scene, &["-o", "r.h5", "--resume"])
            };
            let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", &what);
            assert_same_run(&reference, &file, &what);
            std::fs::remove_file(d.join("r.h5")).unwrap();
        }
        // Checkpoints after every round change nothing either, and go once
        // the file is there.
        let cmd = plain(
            &scene,
            &["-o", "c.h5", "--checkpoint-every", EVERY_ITERATION],
        );
        let file = resumed(d, cmd, "c.h5", "c.h5.ckpt", what);
        assert_same_run(&reference, &file, &format!("{what}: checkpointing run"));
    }
}

/// A deletion killed with SIGKILL (no chance to clean up) once its first
/// checkpoint is on disk resumes to the same bits: algorithm 2 over
/// 2.6e5 candidates, about 80 rounds of a few hundredths of a second each.
#[test]
fn a_deletion_killed_with_sigkill_resumes_to_the_same_bits() {
    // About 1.1 s on idle cores (box 0.06 took 0.5 s since algorithm 2's
    // independent sets: too close to the first checkpoint at 0.2 s).
    let scene = [
        "--box",
        "0.08,0.08,0.08",
        "--radius",
        "0.001",
        "--algorithm",
        "2",
    ];
    killed_with_sigkill_after_the_first_checkpoint(&scene);
}

/// The rounds done when the checkpoint at `path` was written.
fn rounds_of(path: &Path) -> u64 {
    let f = open_h5(path, false);
    let value = f.attr("state_deletion_rounds").unwrap();
    value.read_scalar::<u64>().unwrap()
}

/// The checkpoint's candidate states and candidates per plane.
fn checkpoint_columns(path: &Path) -> (Vec<u8>, Vec<u64>) {
    let f = open_h5(path, false);
    let state = f.dataset("candidates/state").unwrap().read_raw().unwrap();
    let planes = f.dataset("candidates/plane_count").unwrap();
    (state, planes.read_raw().unwrap())
}

#[test]
fn a_deletion_checkpoint_resumes_on_another_number_of_ranks() {
    let Some(mpirun) = mpirun("deletion resume on another number of ranks") else {
        return;
    };
    // Algorithm 2 with walls, algorithm 1 on levels, priority.
    for case in [&CASES[2], &CASES[3], &CASES[4]] {
        let (what, _, _, k) = *case;
        let (dir, scene, reference) = uninterrupted(case);
        let d = dir.path();
        // (writers, failing rank, [(readers, by `packgen resume`)])
        type Ranks = (usize, usize, &'static [(usize, bool)]);
        let cases: [Ranks; 2] = [(3, 1, &[(2, true), (1, false)]), (1, 0, &[(3, true)])];
        for (writers, failing, readers) in cases {
            for &(n, alone) in readers {
                let what = format!("{what}: written on {writers}, resumed on {n} (alone: {alone})");
                let extra = ["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION];
                let mut cmd = if writers == 1 {
                    plain(&scene, &extra)
                } else {
                    ranks(&mpirun, writers, &scene, &extra)
                };
                cmd.env("PACKGEN_FAIL_AT", format!("{failing}:delete-round-{k}"));
                killed(d, cmd, "r.h5.ckpt", &what);
                assert_eq!(rounds_of(&d.join("r.h5.ckpt")), k, "{what}");
                std::fs::copy(d.join("r.h5.ckpt"), d.join(format!("w{writers}.ckpt"))).unwrap();
                let cmd = match (alone, n) {
                    (true, _) => resume_cmd(Some(&mpirun), n, "r.h5.ckpt", &[]),
                    (false, 1) => plain(&scene, &["-o", "r.h5", "--resume"]),
                    (false, _) => ranks(&mpirun, n, &scene, &["-o", "r.h5", "--resume"]),
                };
                let file = resumed(d, cmd, "r.h5", "r.h5.ckpt", &what);
                if case.2.contains(&"1") {
                    // Algorithm 1's trace counts halo exchange rounds,
                    // which depend on the rank count.
                    assert_same_particles(&reference, &file, &what);
                } else {
                    assert_same_run(&reference, &file, &what);
                }
                std::fs::remove_file(d.join("r.h5")).unwrap();
            }
        }
        let (w1, w3) = (
            checkpoint_columns(&d.join("w1.ckpt")),
            checkpoint_columns(&d.join("w3.ckpt")),
        );
        assert_eq!(w1, w3, "{what}: checkpoints of 1 and 3 ranks");
        assert!(w1.0.iter().any(|&s| s != 0), "{what}: nothing decided");
    }
}

#[test]
fn a_deletion_checkpoint_of_another_scene_or_damaged_is_refused() {
    let dir = tempdir();
    let d = dir.path();
    let scene = scene_of(&CASES[2]);
    let every = ["-o", "r.h5", "--checkpoint-every", EVERY_ITERATION];
    let mut cmd = plain(&scene, &every);
    cmd.env("PACKGEN_FAIL_AT", "0:delete-round-3");
    killed(d, cmd, "r.h5.ckpt", "algorithm 2");
    let good = std::fs::read(d.join("r.h5.ckpt")).unwrap();
    // Another seed, another algorithm, another box: refused naming the key
    // before any candidate is drawn.
    let others: [(&[&str], &str); 3] = [
        (
            &["--box", "16,12,12", "--algorithm", "2", "--seed", "8"],
            "--seed",
        ),
        (&["--box", "16,12,12", "--algorithm", "1"], "--algorithm"),
        (&["--box", "16,12,13", "--algorithm", "2"], "--box"),
    ];
    for (other, key) in others {
        let out = run(d, plain(other, &["-o", "r.h5", "--resume"]));
        refused(d, &out, 2, &[key, "differs from the checkpoint"], key);
    }
    // A relaxation's scene given a deletion's checkpoint.
    let relax = ["--box", "16,12,12", "--target-fraction", "0.5"];
    let out = run(d, plain(&relax, &["-o", "r.h5", "--resume"]));
    refused(d, &out, 2, &["r.h5.ckpt", "checkpoint"], "relaxation scene");
    // A state byte out of range, candidates per plane of another scene, and
    // the format of before algorithm 1's bands were halved (its band index
    // would name other candidates).
    type Damage = (&'static str, fn(&hdf5::File), &'static str);
    let damage: [Damage; 3] = [
        (
            "a state byte out of range",
            |f| {
                let ds = f.dataset("candidates/state").unwrap();
                let mut s = ds.read_raw::<u8>().unwrap();
                s[0] = 0x80;
                ds.write_raw(&s).unwrap();
            },
            "out of range",
        ),
        (
            "candidates moved between planes",
            |f| {
                let ds = f.dataset("candidates/plane_count").unwrap();
                let mut c = ds.read_raw::<u64>().unwrap();
                c[0] += 1;
                c[1] -= 1;
                ds.write_raw(&c).unwrap();
            },
            "per cell plane",
        ),
        (
            "a checkpoint of format 2",
            |f| replace_text_attr(f, "format", "packgen checkpoint 2"),
            "expected \"packgen checkpoint 3\"",
        ),
    ];
    for (what, change, message) in damage {
        std::fs::write(d.join("r.h5.ckpt"), &good).unwrap();
        change(&open_h5(d.join("r.h5.ckpt"), true));
        let out = run(d, resume_cmd(None, 1, "r.h5.ckpt", &["-o", "r.h5"]));
        let names = ["r.h5.ckpt", "not a usable packgen checkpoint", message];
        refused(d, &out, 2, &names, what);
    }
}
