//! The determinism contract across ranks and threads: `mpirun -n 1..4` and
//! one process on 1 or 2 threads write the same particles, bit for bit, for
//! walls and periodic boxes, mono- and polydisperse (also wide, on levels
//! of cells), algorithms 1, 2 and priority, refill, and relaxation.

use crate::common::*;
use std::path::Path;

fn scenes() -> Vec<(&'static str, Vec<&'static str>)> {
    vec![
        (
            "walls, mono, algorithm 2",
            vec![
                "--box",
                "24,12,10",
                "--algorithm",
                "2",
                "--insertion-fraction",
                "2",
            ],
        ),
        (
            "periodic, mono, algorithm 1",
            vec![
                "--box",
                "24,12,10",
                "--periodic",
                "xyz",
                "--algorithm",
                "1",
                "--insertion-fraction",
                "3",
            ],
        ),
        (
            "periodic x only, poly, algorithm 2, target",
            vec![
                "--box",
                "20,14,10",
                "--periodic",
                "x",
                "--psd",
                "uniform:0.4,1.0",
                "--target-fraction",
                "0.15",
            ],
        ),
        (
            "periodic, mono, relaxation to 0.60",
            vec![
                "--box",
                "18,12,12",
                "--periodic",
                "xyz",
                "--target-fraction",
                "0.60",
            ],
        ),
        (
            "walls and periodic y, poly, relaxation to 0.55",
            vec![
                "--box",
                "20,12,12",
                "--periodic",
                "y",
                "--psd",
                "uniform:0.5,1.0",
                "--target-fraction",
                "0.55",
            ],
        ),
        (
            "walls, lognormal, algorithm 1",
            vec![
                "--box",
                "20,12,12",
                "--psd",
                "lognormal:0.6,0.25",
                "--algorithm",
                "1",
            ],
        ),
    ]
}

/// Runs `args` as one process on 1 and 2 threads and under `mpirun -n
/// 1..4` (one thread each, and 2 ranks of 2 threads), and asserts every
/// file holds the same particles, bit for bit; the 2-rank file must also
/// pass the independent checker (overlap tolerance `tol`), and the run
/// must have gone through each stage of `stages` (so the scene tests what
/// it claims to).
fn assert_rank_invariant(mpirun: &Path, what: &str, args: &[&str], tol: &str, stages: &[&str]) {
    let dir = tempdir();
    let run_plain = |threads: &str, name: &str| {
        let mut a = args.to_vec();
        a.extend(["-q", "--threads", threads, "-o", name]);
        ok(dir.path(), &a);
        read(&dir.path().join(name))
    };
    let plain = run_plain("1", "plain.h5");
    assert!(
        plain.id.len() > 50,
        "{what}: too few particles to mean anything"
    );
    for stage in stages {
        assert!(
            plain.diagnostics.iter().any(|d| d.0 == *stage),
            "{what}: the run has no {stage} stage"
        );
    }
    assert_same_particles(
        &plain,
        &run_plain("2", "threads2.h5"),
        &format!("{what}: 1 vs 2 threads"),
    );
    let runs = [(1, "1"), (2, "1"), (3, "1"), (4, "1"), (2, "2")];
    for (ranks, threads) in runs {
        let name = format!("n{ranks}t{threads}.h5");
        let file = packing_on_ranks(mpirun, dir.path(), ranks, threads, args, &name);
        assert_same_particles(
            &plain,
            &file,
            &format!("{what}: 1 process vs {ranks} ranks of {threads} threads"),
        );
        if (ranks, threads) == (2, "1") {
            if let Some(ok) = independent_check(&dir.path().join(&name), tol) {
                assert!(ok, "{what}: the 2-rank packing fails check_packing");
            }
        }
    }
}

#[test]
fn same_particles_on_1_2_3_4_ranks() {
    let Some(mpirun) = mpirun("the rank-invariance test") else {
        return;
    };
    for (what, args) in scenes() {
        assert_rank_invariant(&mpirun, what, &args, "1e-9", &[]);
    }
}

/// Wide lognormal scenes (size ratio about 30), where the deletion's
/// conflict search, the refill and the overlap measurement run on levels of
/// cells: the datasets are the same on 1 to 4 ranks and 1 or 2 threads.
#[test]
fn wide_lognormal_on_levels_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the wide-distribution rank-invariance test") else {
        return;
    };
    let scenes: [(&str, &[&str]); 3] = [
        (
            "walls, wide lognormal, algorithm 2",
            &[
                "--box",
                "6,3,3",
                "--insertion-fraction",
                "1.5",
                "--algorithm",
                "2",
            ],
        ),
        (
            "periodic xyz (two cells across), wide lognormal, algorithm 1",
            &[
                "--box",
                "6,2.5,2.5",
                "--periodic",
                "xyz",
                "--insertion-fraction",
                "2",
                "--algorithm",
                "1",
            ],
        ),
        (
            "periodic x, wide lognormal, algorithm 2, refill 5",
            &[
                "--box",
                "6,3,3",
                "--periodic",
                "x",
                "--insertion-fraction",
                "1.5",
                "--algorithm",
                "2",
                "--refill",
                "5",
            ],
        ),
    ];
    for (what, scene) in scenes {
        let mut args = vec!["--psd", "lognormal:0.05,0.6"];
        args.extend_from_slice(scene);
        // The scene must take the level search, or this tests nothing new.
        let dir = tempdir();
        let mut probe = args.clone();
        probe.extend(["-o", "probe.h5"]);
        let out = ok(dir.path(), &probe);
        let said = String::from_utf8_lossy(&out.stderr).to_string()
            + &String::from_utf8_lossy(&out.stdout);
        assert!(
            said.contains("levels of cells"),
            "{what}: no level search:\n{said}"
        );
        let stages: &[&str] = if what.contains("refill") {
            &["delete", "refill"]
        } else {
            &["delete"]
        };
        assert_rank_invariant(&mpirun, what, &args, "1e-9", stages);
    }
}

#[test]
fn priority_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the priority rank-invariance test") else {
        return;
    };
    let args = [
        "--box",
        "24,12,10",
        "--algorithm",
        "priority",
        "--insertion-fraction",
        "3",
    ];
    assert_rank_invariant(&mpirun, "walls, mono, priority", &args, "1e-9", &["delete"]);
}

#[test]
fn priority_with_refill_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the refill rank-invariance test") else {
        return;
    };
    let dir = tempdir();
    let base = [
        "--box",
        "20,12,10",
        "--periodic",
        "xz",
        "--psd",
        "uniform:0.5,1.0",
        "--algorithm",
        "priority",
        "--insertion-fraction",
        "5",
    ];
    let mut args = base.to_vec();
    args.extend(["--refill", "10"]);
    // Refill must add spheres here, or this would only test priority again.
    let mut without = base.to_vec();
    without.extend(["-q", "-o", "without.h5"]);
    ok(dir.path(), &without);
    let mut with = args.clone();
    with.extend(["-q", "-o", "with.h5"]);
    ok(dir.path(), &with);
    let (before, after) = (
        read(&dir.path().join("without.h5")).id.len(),
        read(&dir.path().join("with.h5")).id.len(),
    );
    assert!(after > before, "refill added nothing: {before} -> {after}");
    assert_rank_invariant(
        &mpirun,
        "periodic xz, poly, priority, refill 10",
        &args,
        "1e-9",
        &["refill"],
    );
}

#[test]
fn relaxation_periodic_mono_062_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the relaxation (0.62) rank-invariance test") else {
        return;
    };
    let args = [
        "--box",
        "18,12,12",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.62",
    ];
    assert_rank_invariant(
        &mpirun,
        "periodic, mono, relaxation to 0.62",
        &args,
        "1e-6",
        &["relax"],
    );
}

/// The quench of one radius (no growth schedule: FIRE's first time step
/// 0.5, `relax::fire::first_step`) and its pair sum without the group skip.
#[test]
fn relaxation_periodic_mono_quench_060_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the relaxation (quench, 0.60) rank-invariance test") else {
        return;
    };
    let args = [
        "--box",
        "14,12,12",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.6",
    ];
    assert_rank_invariant(
        &mpirun,
        "periodic, mono, quench to 0.60",
        &args,
        "1e-6",
        &["relax"],
    );
}

#[test]
fn relaxation_walled_poly_055_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the relaxation (walls, 0.55) rank-invariance test") else {
        return;
    };
    let args = [
        "--box",
        "20,12,12",
        "--psd",
        "uniform:0.5,1.0",
        "--target-fraction",
        "0.55",
    ];
    assert_rank_invariant(
        &mpirun,
        "walls, poly, relaxation to 0.55",
        &args,
        "1e-6",
        &["relax"],
    );
}

/// A wide lognormal distribution (radius ratio about 1:120): relaxation's
/// force kernel runs on levels of cells, whose candidates are found in
/// each rank's own cells and summed in id order.
#[test]
fn relaxation_wide_lognormal_on_levels_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the relaxation (wide lognormal, levels) rank-invariance test")
    else {
        return;
    };
    let args = [
        "--box",
        "2.3,2.3,5.4",
        "--periodic",
        "xyz",
        "--psd",
        "lognormal:0.05,0.6",
        "--target-fraction",
        "0.55",
    ];
    let dir = tempdir();
    let mut probe = args.to_vec();
    probe.extend(["-o", "probe.h5"]);
    let stderr = String::from_utf8_lossy(&ok(dir.path(), &probe).stderr).into_owned();
    assert!(stderr.contains("levels of cells"), "{stderr}");
    assert_rank_invariant(
        &mpirun,
        "periodic, lognormal 0.05/0.6, relaxation to 0.55 on levels of cells",
        &args,
        "1e-6",
        &["relax"],
    );
}

/// A distribution whose volume a few large spheres hold (1 % of radius
/// 0.25 among radius 0.05): the first draw of seed 6 falls short of 0.5
/// (0.4657), so an extra insertion round is drawn, from each cell's stream
/// for (seed, cell, round) and decided on exact global sums: the same
/// spheres on 1-4 ranks and 1-2 threads.
#[test]
fn relaxation_extra_insert_round_is_rank_and_thread_invariant() {
    let Some(mpirun) = mpirun("the extra insertion round rank-invariance test") else {
        return;
    };
    let args = [
        "--box",
        "1.5,1.5,3",
        "--periodic",
        "xyz",
        "--psd",
        "discrete:0.05@0.99,0.25@0.01",
        "--target-fraction",
        "0.5",
        "--seed",
        "6",
    ];
    // The round must happen here, or this would test the first draw only.
    let dir = tempdir();
    let mut probe = args.to_vec();
    probe.extend(["-o", "probe.h5"]);
    let stderr = String::from_utf8_lossy(&ok(dir.path(), &probe).stderr).into_owned();
    assert!(stderr.contains("round 1 draws"), "{stderr}");
    assert_rank_invariant(
        &mpirun,
        "periodic, discrete 0.05/0.25, relaxation to 0.5 with an extra insertion round",
        &args,
        "1e-6",
        &["relax"],
    );
}

#[test]
fn bad_input_is_reported_once_and_every_rank_exits() {
    let Some(mpirun) = mpirun("the bad-input test on 3 ranks") else {
        return;
    };
    let dir = tempdir();
    let mut cmd = mpi_packgen(&mpirun, 3);
    cmd.args(["--radius", "-1", "-o", "x.h5"]);
    let out = run_in(dir.path(), cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert_eq!(
        stderr.matches("--radius").count(),
        1,
        "reported once: {stderr}"
    );
    assert!(!stderr.contains("panicked"));
    assert!(!dir.path().join("x.h5").exists());
}

#[test]
fn too_many_ranks_names_the_largest_usable_count() {
    let Some(mpirun) = mpirun("the too-many-ranks test") else {
        return;
    };
    let dir = tempdir();
    let mut cmd = mpi_packgen(&mpirun, 4);
    cmd.args(["--box", "6,6,6", "-o", "x.h5"]);
    let out = run_in(dir.path(), cmd);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("at most 3 ranks"), "{stderr}");
}
