//! A rank that fails alone (`PACKGEN_FAIL_AT=RANK:STAGE`, `src/fault.rs`)
//! ends the whole job: exit 1, one packgen message naming the rank and the
//! stage, no output file and no partial file, never a hang.

use crate::common::*;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Longer than any of these runs takes when it works (well under a second
/// here): reaching it means the ranks hung.
const HANG: Duration = Duration::from_secs(60);

/// Runs `cmd` in `dir`, killing it (and failing) if it outlives [`HANG`].
fn run_or_hang(dir: &Path, mut cmd: Command, what: &str) -> Output {
    let mut child = cmd
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let start = Instant::now();
    while child.try_wait().expect("waits").is_none() {
        if start.elapsed() > HANG {
            child.kill().ok();
            panic!("{what}: still running after {HANG:?}: the ranks hang");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().expect("output")
}

/// Asserts what a failed run must leave: exit 1, exactly one packgen error
/// line naming `rank` and `stage`, and nothing at the output path.
fn assert_failed_cleanly(dir: &Path, out: &Output, rank: usize, stage: &str, what: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{what}: {stderr}");
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("packgen: error"))
        .collect();
    assert_eq!(lines.len(), 1, "{what}: {stderr}");
    assert!(
        lines[0].contains(&format!("rank {rank}")) && lines[0].contains(stage),
        "{what}: {}",
        lines[0]
    );
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("out.h5") || n.contains("out.xmf"))
        .collect();
    assert!(left.is_empty(), "{what}: left {left:?}");
}

#[test]
fn a_rank_failing_alone_ends_every_rank() {
    let scenes: [(&[&str], usize, &str); 4] = [
        (&["--algorithm", "1"], 1, "delete"),
        (&["--algorithm", "2"], 0, "insert"),
        (&["--target-fraction", "0.55"], 1, "relax"),
        (&["--algorithm", "1"], 1, "measure and write"),
    ];
    let Some(mpirun) = mpirun("the failing-rank test") else {
        return;
    };
    for (args, rank, stage) in scenes {
        let dir = tempdir();
        let what = format!("rank {rank} failing at {stage} of {args:?}");
        let mut cmd = mpi_packgen(&mpirun, 2);
        cmd.args(["--box", "20,20,20", "--radius", "1", "-q", "-o", "out.h5"])
            .args(args)
            .env("PACKGEN_FAIL_AT", format!("{rank}:{stage}"));
        let out = run_or_hang(dir.path(), cmd, &what);
        assert_failed_cleanly(dir.path(), &out, rank, stage, &what);
    }
}

#[test]
fn one_process_failing_says_so_once() {
    let dir = tempdir();
    let mut cmd = packgen();
    cmd.args(["--box", "20,20,20", "--radius", "1", "-q", "-o", "out.h5"])
        .env("PACKGEN_FAIL_AT", "0:delete");
    let out = run_or_hang(dir.path(), cmd, "one process");
    assert_failed_cleanly(dir.path(), &out, 0, "delete", "one process");
    // Another rank's fault does nothing here.
    let mut cmd = packgen();
    cmd.args(["--box", "20,20,20", "--radius", "1", "-q", "-o", "out.h5"])
        .env("PACKGEN_FAIL_AT", "1:delete");
    assert!(run_or_hang(dir.path(), cmd, "other rank").status.success());
}

#[test]
fn a_rank_killed_with_sigkill_ends_the_job_without_a_file() {
    let Some(mpirun) = mpirun("the killed-rank test") else {
        return;
    };
    let dir = tempdir();
    // A relaxation of a few seconds, so that there is time to kill a rank.
    let name = format!("killed-{}.h5", std::process::id());
    let mut cmd = mpi_packgen(&mpirun, 2);
    cmd.args(["--box", "50,50,50", "--radius", "1", "--periodic", "xyz"])
        .args([
            "--target-fraction",
            "0.62",
            "--growth-steps",
            "0",
            "-q",
            "-o",
            &name,
        ])
        .current_dir(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut job = cmd.spawn().expect("mpirun starts");
    // The ranks are the processes running the binary with this output name.
    let pattern = format!("^{} .*{name}", env!("CARGO_BIN_EXE_packgen"));
    let start = Instant::now();
    let rank = loop {
        let out = Command::new("pgrep")
            .args(["-f", &pattern])
            .output()
            .expect("pgrep");
        let pids = String::from_utf8_lossy(&out.stdout).into_owned();
        if let Some(pid) = pids.split_whitespace().next() {
            break pid.to_string();
        }
        assert!(
            job.try_wait().expect("waits").is_none(),
            "the job ended before a rank could be killed"
        );
        assert!(start.elapsed() < HANG, "no rank started");
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(300));
    let killed = Command::new("kill")
        .args(["-9", &rank])
        .status()
        .expect("kill");
    assert!(killed.success(), "kill -9 {rank}");
    while job.try_wait().expect("waits").is_none() {
        if start.elapsed() > HANG {
            job.kill().ok();
            panic!("mpirun still running {HANG:?} after a rank was killed");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = job.wait_with_output().expect("output");
    assert!(
        !out.status.success(),
        "mpirun exited 0 after a rank was killed"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(&name) || n.ends_with(".xmf"))
        .collect();
    assert!(left.is_empty(), "left {left:?}");
}

/// Two ranks on one node share its memory: a relaxing scene that needs 60 %
/// of the node's available memory on each of 2 ranks (120 % together) is
/// refused before anything is allocated, exit 2 naming the option. (Every
/// rank is also told to fail as insertion starts, so that a run the check
/// let through would stop there instead of allocating.)
#[test]
fn ranks_on_one_node_share_its_memory() {
    let Some(mpirun) = mpirun("the shared-memory check") else {
        return;
    };
    let info = std::fs::read_to_string("/proc/meminfo").unwrap();
    let kib: f64 = info
        .lines()
        .find(|l| l.starts_with("MemAvailable:"))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .expect("MemAvailable in /proc/meminfo");
    // Spheres of radius 1 at 0.6: volume per sphere 4.19 / 0.6; the bytes
    // of each from relax::bytes_per_sphere (one radius).
    let spheres = 1.2 * kib * 1024.0 / packgen::relax::bytes_per_sphere(true, false, true);
    let side = (spheres * 4.18879 / 0.6).cbrt();
    let dir = tempdir();
    let mut cmd = mpi_packgen(&mpirun, 2);
    let side = format!("{side:.1},{side:.1},{side:.1}");
    cmd.args(["--box", &side, "--radius", "1", "--periodic", "xyz"])
        .args(["--target-fraction", "0.6", "-q", "-o", "out.h5"])
        .env("PACKGEN_FAIL_AT", "*:insert");
    let out = run_or_hang(dir.path(), cmd, "a scene over the node's memory");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--target-fraction") && stderr.contains("per rank"),
        "{stderr}"
    );
    assert!(!dir.path().join("out.h5").exists());
}
