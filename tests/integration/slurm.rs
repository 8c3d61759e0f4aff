//! jobs/ under a real scheduler: `jobs/slurm-small.sh` is submitted with
//! `sbatch` to a single-node SLURM with accounting on this machine
//! (`tests/tools/local-slurm.sh`; `.ci/run` starts it), its `#SBATCH` sizes
//! overridden on the command line and a tiny scene as its arguments. The
//! job must end COMPLETED with exit code 0:0 in `sacct` (the batch step and
//! the `srun` step), and its file must hold the same particles, bit for bit,
//! as `mpirun -n 2` writes for the same scene. `jobs/slurm-requeue.sh`
//! is requeued once its checkpoint exists and must resume to the same bits.

use crate::common::*;
use std::path::Path;
use std::process::Command;

const TEST: &str = "the SLURM job script test";

/// True when the local SLURM answers with an idle node and its accounting
/// (`sacct`) answers.
fn slurm_ready() -> bool {
    // Up, idle or running another test's job: a node busy with the other
    // test's job is ready too. (Reading "not idle" as "not started" ran
    // `local-slurm.sh`, which cancels the jobs it finds, and killed the
    // requeue test's restarted job when the tests started apart.)
    let up = Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            let state = String::from_utf8_lossy(&o.stdout).to_string();
            o.status.success()
                && ["idle", "mix", "alloc", "comp"]
                    .iter()
                    .any(|s| state.contains(s))
        });
    let accounting = Command::new("sacct")
        .args(["-n", "-X"])
        .output()
        .is_ok_and(|o| o.status.success());
    up && accounting
}

/// SLURM with accounting, started from the tree's script when it is
/// installed but not running (as root); None to skip (see [`require`]).
fn slurm() -> Option<()> {
    tool("sbatch", "slurm-wlm", TEST)?;
    tool("sacct", "slurm-client", TEST)?;
    if !slurm_ready() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/local-slurm.sh");
        let out = Command::new("bash").arg(&script).output();
        if let Some(out) = out.ok().filter(|o| !o.status.success()) {
            eprintln!(
                "{}: {}",
                script.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    require(
        slurm_ready().then_some(()),
        "a running SLURM with accounting (tests/tools/local-slurm.sh, as root)",
        TEST,
    )
}

/// The `sacct` rows (State|ExitCode) of job `id`: batch script and steps.
/// Accounting lags the job's end by a moment, so wait for every row to
/// leave the running states.
fn sacct_rows(id: &str) -> Vec<String> {
    let mut rows = Vec::new();
    for _ in 0..60 {
        let out = Command::new("sacct")
            .args(["-j", id, "-n", "-P", "-o", "JobID,State,ExitCode"])
            .output()
            .expect("sacct runs");
        rows = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(str::to_string)
            .collect();
        let settled = !rows.is_empty()
            && rows.iter().all(|r| {
                !r.contains("RUNNING") && !r.contains("PENDING") && !r.contains("COMPLETING")
            });
        if settled {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    rows
}

/// The scene both jobs run, scaled down to seconds on 2 ranks.
const SCENE: [&str; 8] = [
    "--box",
    "24,16,16",
    "--periodic",
    "x",
    "--algorithm",
    "1",
    "--seed",
    "7",
];

/// Submits `script` (under jobs/) with the `#SBATCH` overrides `sizes` and
/// [`SCENE`] writing `name`.h5 in `dir`, waits for it, and asserts that
/// `sacct` says COMPLETED and 0:0 for the job and each of its steps.
/// Returns the file.
fn submit(dir: &Path, script: &str, sizes: &[&str], name: &str) -> std::path::PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("jobs")
        .join(script);
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_packgen")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let file = dir.join(format!("{name}.h5"));
    let log_name = format!("{name}.log");
    let out = Command::new("timeout")
        .arg("300")
        .args(["sbatch", "--parsable", "--wait"])
        .arg(format!("--job-name=packgen-test-{name}"))
        .args(sizes)
        .args(["--time=00:05:00", "-o", &log_name])
        .arg(format!("--chdir={}", dir.display()))
        .arg(&script)
        .args(SCENE)
        .arg("-o")
        .arg(&file)
        .arg("--force")
        .env("PATH", path)
        .current_dir(dir)
        .output()
        .expect("sbatch runs");
    let log = std::fs::read_to_string(dir.join(&log_name)).unwrap_or_default();
    assert!(
        out.status.success(),
        "{name}: sbatch --wait failed ({:?}): {}\njob log:\n{log}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    let id = String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap()
        .to_string();
    assert!(id.parse::<u64>().is_ok(), "{name}: job id {id:?}");
    let rows = sacct_rows(&id);
    // The job, its batch step and the srun step.
    assert!(rows.len() >= 3, "{name}: sacct rows for job {id}: {rows:?}");
    for row in &rows {
        assert!(
            row.ends_with("|COMPLETED|0:0"),
            "{name}: job {id}: {rows:?}\n{log}"
        );
    }
    assert!(
        log.contains("on 2 rank(s), 1 thread(s) each"),
        "{name}: {log}"
    );
    file
}

/// `jobs/slurm-small.sh` and `jobs/slurm-large.sh`, scaled to 2 ranks x 1
/// thread on one node: COMPLETED, 0:0, and the `mpirun -n 2` file's
/// particles, bit for bit.
#[test]
fn slurm_jobs_complete_with_the_mpirun_file() {
    let Some(()) = slurm() else { return };
    let Some(mpirun) = mpirun(TEST) else { return };
    let dir = tempdir();
    let d = dir.path();
    let mpi_file = d.join("mpirun.h5");
    let mut cmd = mpi_packgen(&mpirun, 2);
    cmd.args(SCENE).arg("-o").arg(&mpi_file).arg("-q");
    let out = run_in(d, cmd);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference = read(&mpi_file);
    assert!(
        !reference.id.is_empty(),
        "the mpirun file holds no particles"
    );
    let jobs: [(&str, &[&str]); 2] = [
        (
            "slurm-small.sh",
            &["--ntasks=2", "--cpus-per-task=1", "--mem-per-cpu=256M"],
        ),
        (
            "slurm-large.sh",
            &[
                "--nodes=1",
                "--ntasks-per-node=2",
                "--cpus-per-task=1",
                "--mem-per-cpu=256M",
            ],
        ),
    ];
    for (script, sizes) in jobs {
        let name = script.trim_end_matches(".sh");
        let file = submit(d, script, sizes, name);
        assert_same_particles(
            &read(&file),
            &reference,
            &format!("sbatch jobs/{script} vs mpirun -n 2"),
        );
    }
}

/// `jobs/slurm-requeue.sh`: a relaxation job requeued (`scontrol requeue`)
/// once its checkpoint is on disk restarts, resumes from the checkpoint,
/// ends COMPLETED, and writes the particles of an uninterrupted run, bit
/// for bit.
#[test]
fn a_requeued_relaxation_job_resumes_to_the_same_bits() {
    let Some(()) = slurm() else { return };
    let scene = [
        "--box",
        // 77 006 spheres, 7.6 s of relaxation on one process here: the
        // first checkpoint comes after 0.5 s, so the requeue has seconds to
        // land before the end. With box 50 (1.6 s on 2 ranks) a CI run's
        // requeue landed after the write, and the job ended without
        // resuming (a requeue after the write ends the job at once).
        "80,80,80",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.63",
    ];
    let dir = tempdir();
    let d = dir.path();
    ok(d, &[&scene[..], &["-q", "-o", "plain.h5"]].concat());
    let reference = read(&d.join("plain.h5"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("jobs/slurm-requeue.sh");
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_packgen")).parent().unwrap();
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let ckpt = d.join("r.ckpt");
    let out = Command::new("sbatch")
        .args(["--parsable", "--job-name=packgen-test-requeue"])
        .args(["--ntasks=2", "--cpus-per-task=1", "--mem-per-cpu=256M"])
        .args(["--time=00:05:00", "-o", "requeue.log"])
        .arg(format!("--chdir={}", d.display()))
        .arg(&script)
        .args(scene)
        .args(["-o", "r.h5", "-q"])
        .env("PATH", path)
        .env("PACKGEN_CHECKPOINT", &ckpt)
        .env("PACKGEN_CHECKPOINT_EVERY", "0.5")
        .env(NO_LOCKING.0, NO_LOCKING.1)
        .current_dir(d)
        .output()
        .expect("sbatch runs");
    assert!(
        out.status.success(),
        "sbatch: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let id = String::from_utf8_lossy(&out.stdout)
        .trim()
        .split(';')
        .next()
        .unwrap()
        .to_string();
    let log = || std::fs::read_to_string(d.join("requeue.log")).unwrap_or_default();
    let start = std::time::Instant::now();
    while !ckpt.exists() {
        assert!(
            !d.join("r.h5").exists(),
            "the job ended before its first checkpoint:\n{}",
            log()
        );
        assert!(
            start.elapsed().as_secs() < 240,
            "no checkpoint after 240 s:\n{}",
            log()
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let requeued = Command::new("scontrol")
        .args(["requeue", &id])
        .output()
        .expect("scontrol runs");
    assert!(
        requeued.status.success(),
        "scontrol requeue {id}: {}",
        String::from_utf8_lossy(&requeued.stderr)
    );
    // The restarted job runs to its end.
    let state = loop {
        let out = Command::new("sacct")
            .args(["-j", &id, "-X", "-n", "-P", "-o", "State,ExitCode"])
            .output()
            .expect("sacct runs");
        let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let pending = Command::new("squeue")
            .args(["-h", "-j", &id])
            .output()
            .is_ok_and(|o| !String::from_utf8_lossy(&o.stdout).trim().is_empty());
        if !pending && (text.starts_with("COMPLETED") || text.starts_with("FAILED")) {
            break text;
        }
        assert!(
            start.elapsed().as_secs() < 400,
            "job {id} still {text:?}:\n{}",
            log()
        );
        std::thread::sleep(std::time::Duration::from_millis(500));
    };
    let log = log();
    assert_eq!(state, "COMPLETED|0:0", "job {id}:\n{log}");
    assert!(
        log.contains("resuming from"),
        "job {id} did not resume:\n{log}"
    );
    assert!(!ckpt.exists(), "the checkpoint was kept");
    assert_same_particles(
        &read(&d.join("r.h5")),
        &reference,
        "requeued job vs one process",
    );
}

/// `jobs/slurm-requeue.sh` restarted after its first run had written the
/// file and removed the checkpoint (a requeue that lands in the last
/// moments of a run): it ends at once with exit 0 and leaves the file as it
/// was, instead of refusing to overwrite it. The script is run directly, as
/// SLURM's restart would run it (no scheduler needed: this branch runs
/// neither `srun` nor packgen).
#[test]
fn a_requeue_after_the_write_ends_the_job_with_the_file() {
    let dir = tempdir();
    let d = dir.path();
    let out = d.join("done.h5");
    std::fs::write(&out, b"the first run's file").unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("jobs/slurm-requeue.sh");
    for form in [vec!["-o", "done.h5"], vec!["--output=done.h5"]] {
        let run = Command::new("bash")
            .arg(&script)
            .args(["--box", "20,20,20", "--target-fraction", "0.6"])
            .args(&form)
            .env("SLURM_JOB_ID", "7")
            .env("SLURM_RESTART_COUNT", "1")
            .env("SLURM_SUBMIT_DIR", d)
            .env("PATH", "/usr/bin:/bin")
            .current_dir(d)
            .output()
            .expect("bash runs");
        let said = String::from_utf8_lossy(&run.stdout);
        assert!(
            run.status.success(),
            "{form:?}: {said}{}",
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(said.contains("was written before the requeue"), "{said}");
        assert_eq!(std::fs::read(&out).unwrap(), b"the first run's file");
    }
}
