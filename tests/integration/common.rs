//! Shared helpers: running the binary, reading outputs, the independent
//! checker, and finding mpirun.

use packgen::write::{read_packing, PackingFile};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The built binary.
pub fn packgen() -> Command {
    Command::new(env!("CARGO_BIN_EXE_packgen"))
}

/// A fresh temporary directory.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temporary directory")
}

/// Runs `cmd` in `dir` and returns its output.
pub fn run_in(dir: &Path, mut cmd: Command) -> Output {
    cmd.current_dir(dir).output().expect("packgen runs")
}

/// Runs packgen with `args` in `dir`, asserting success.
pub fn ok(dir: &Path, args: &[&str]) -> Output {
    let mut cmd = packgen();
    cmd.args(args);
    let out = run_in(dir, cmd);
    assert!(
        out.status.success(),
        "packgen {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Reads a packing written by packgen.
pub fn read(path: &Path) -> PackingFile {
    read_packing(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// Debian's python with h5py and scipy, needed by the shared checker.
fn checker() -> Option<(PathBuf, PathBuf)> {
    let python = PathBuf::from("/usr/bin/python3");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/tools/check_packing.py");
    if !python.exists() || !script.exists() {
        return None;
    }
    let probe = Command::new(&python)
        .args(["-c", "import h5py, scipy"])
        .output()
        .ok()?;
    probe.status.success().then_some((python, script))
}

/// Runs ../shared/tools/check_packing.py on `file`; false when it finds a
/// problem, None (with a message) when the checker is not available here.
pub fn independent_check(file: &Path, tol: &str) -> Option<bool> {
    let Some((python, script)) = checker() else {
        eprintln!("skipping the independent check: /usr/bin/python3 with h5py and scipy, or ../shared/tools/check_packing.py, is missing");
        return None;
    };
    let out = Command::new(python)
        .arg(script)
        .arg(file)
        .args(["--tol", tol])
        .output()
        .expect("checker runs");
    if !out.status.success() {
        eprintln!("check_packing: {}", String::from_utf8_lossy(&out.stdout));
    }
    Some(out.status.success())
}

/// `mpirun` if it is installed.
pub fn mpirun() -> Option<PathBuf> {
    let out = Command::new("sh")
        .args(["-c", "command -v mpirun"])
        .output()
        .ok()?;
    let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
    (out.status.success() && !path.is_empty()).then(|| PathBuf::from(path))
}

/// `mpirun -n ranks packgen`, allowed to run as root and oversubscribe.
pub fn mpi_packgen(mpirun: &Path, ranks: usize) -> Command {
    let mut cmd = Command::new(mpirun);
    cmd.args([
        "--allow-run-as-root",
        "--oversubscribe",
        "--bind-to",
        "none",
        "-n",
    ])
    .arg(ranks.to_string())
    .arg(env!("CARGO_BIN_EXE_packgen"));
    cmd.env("OMPI_MCA_rmaps_base_oversubscribe", "1");
    cmd
}

/// Asserts that two packings hold the same particles, value for value.
pub fn assert_same_particles(a: &PackingFile, b: &PackingFile, what: &str) {
    assert_eq!(a.id.len(), b.id.len(), "{what}: particle counts differ");
    assert!(a.id == b.id, "{what}: ids differ");
    assert!(
        a.position
            .iter()
            .zip(&b.position)
            .all(|(p, q)| p.map(f64::to_bits) == q.map(f64::to_bits)),
        "{what}: positions differ"
    );
    assert!(
        a.radius
            .iter()
            .zip(&b.radius)
            .all(|(p, q)| p.to_bits() == q.to_bits()),
        "{what}: radii differ"
    );
    assert_eq!(
        a.packing_fraction.to_bits(),
        b.packing_fraction.to_bits(),
        "{what}: packing fractions differ"
    );
}
