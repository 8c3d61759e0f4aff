//! Shared helpers: running the binary, reading outputs, the independent
//! checker (tests/tools/check_packing.py), and finding external tools, each
//! through [`require`] (skip with a message, or fail when
//! `PACKGEN_REQUIRE_TOOLS=1`).

use packgen::write::{read_packing, PackingFile};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Readers of files this test process wrote itself run without HDF5's
/// file locks: the writer's descriptor (HDF5 does not open with
/// close-on-exec) is inherited, lock and all, by whatever child another
/// test thread spawns meanwhile, and a reader's lock then fails with
/// EAGAIN. A user's packgen process spawns nothing, so only tests see it.
pub const NO_LOCKING: (&str, &str) = ("HDF5_USE_FILE_LOCKING", "FALSE");

/// Opens an HDF5 file in this test process, read-only or for writing,
/// without HDF5's file locks: a descriptor this process opened earlier on
/// the same file may live on, locked, in another test thread's child (see
/// [`NO_LOCKING`]), and a locking open then fails with EAGAIN.
pub fn open_h5(path: impl AsRef<Path>, write: bool) -> hdf5::File {
    let path = path.as_ref();
    let mut builder = hdf5::File::with_options();
    builder.with_fapl(|p| p.file_locking(false));
    let file = if write {
        builder.open_rw(path)
    } else {
        builder.open(path)
    };
    file.unwrap_or_else(|e| panic!("opening {}: {e}", path.display()))
}

/// Replaces the text attribute `name` of `file` with `value` (a file made
/// to look like another version or format).
pub fn replace_text_attr(file: &hdf5::File, name: &str, value: &str) {
    file.delete_attr(name).unwrap();
    let v: hdf5::types::VarLenUnicode = value.parse().unwrap();
    file.new_attr::<hdf5::types::VarLenUnicode>()
        .shape(())
        .create(name)
        .unwrap()
        .write_scalar(&v)
        .unwrap();
}

/// The wide lognormal relaxation of issue 13 (`lognormal:0.05,0.6`,
/// periodic box, target 0.6, radius ratio about 1:120) with `seed` in a
/// cube of `edge` (`"3,3,3"`, the issue's): it runs on levels of cells.
pub fn wide_lognormal<'a>(seed: &'a str, edge: &'a str) -> [&'a str; 10] {
    [
        "--psd",
        "lognormal:0.05,0.6",
        "--periodic",
        "xyz",
        "--target-fraction",
        "0.6",
        "--box",
        edge,
        "--seed",
        seed,
    ]
}

/// The built binary (reading without HDF5 file locks, see [`NO_LOCKING`]).
pub fn packgen() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_packgen"));
    cmd.env(NO_LOCKING.0, NO_LOCKING.1);
    cmd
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

/// The variable that forbids skipping: `.ci/run` exports it.
pub const REQUIRE_TOOLS: &str = "PACKGEN_REQUIRE_TOOLS";

/// What a test does when an external tool it needs is absent: with
/// `PACKGEN_REQUIRE_TOOLS=1` (CI) it fails, naming the tool; otherwise it
/// prints why it skips and the caller returns. Every external tool goes
/// through here: `found` is the tool if it is present.
pub fn require<T>(found: Option<T>, tool: &str, test: &str) -> Option<T> {
    if found.is_some() {
        return found;
    }
    if std::env::var(REQUIRE_TOOLS).is_ok_and(|v| v == "1") {
        panic!("{test}: {tool} is missing, and {REQUIRE_TOOLS}=1 forbids skipping");
    }
    eprintln!("skipping {test}: {tool} is missing (with {REQUIRE_TOOLS}=1 this fails)");
    None
}

/// The in-tree independent checker.
pub fn checker_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/check_packing.py")
}

/// Debian's python, if it imports h5py and scipy (the checker's needs).
pub fn python_with_h5py() -> Option<PathBuf> {
    let python = PathBuf::from("/usr/bin/python3");
    let probe = Command::new(&python)
        .args(["-c", "import h5py, scipy.spatial"])
        .output()
        .ok()?;
    probe.status.success().then_some(python)
}

/// What the checker said about a file.
pub struct Verdict {
    /// Exit status 0: every check holds.
    pub ok: bool,
    /// Its exit status.
    pub code: Option<i32>,
    /// Its JSON line.
    pub report: String,
}

/// Runs tests/tools/check_packing.py on `file` with extra `args`; None
/// when python3 with h5py and scipy is missing (see [`require`]).
pub fn run_checker(file: &Path, args: &[&str], test: &str) -> Option<Verdict> {
    const TOOL: &str = "/usr/bin/python3 with h5py and scipy (the independent checker)";
    let python = require(python_with_h5py(), TOOL, test)?;
    let out = Command::new(python)
        .arg(checker_script())
        .arg(file)
        .args(args)
        .env(NO_LOCKING.0, NO_LOCKING.1)
        .output()
        .expect("checker runs");
    Some(Verdict {
        ok: out.status.success(),
        code: out.status.code(),
        report: format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    })
}

/// Runs the independent checker on `file` with overlap tolerance `tol`;
/// false when it finds a problem, None when it cannot run here and skipping
/// is allowed.
pub fn independent_check(file: &Path, tol: &str) -> Option<bool> {
    let verdict = run_checker(file, &["--tol", tol], "the independent check")?;
    if !verdict.ok {
        eprintln!("check_packing: {}", verdict.report);
    }
    Some(verdict.ok)
}

/// The program `name` on PATH, if it is installed.
pub fn find_tool(name: &str) -> Option<PathBuf> {
    let out = Command::new("sh")
        .args(["-c", &format!("command -v {name}")])
        .output()
        .ok()?;
    let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
    (out.status.success() && !path.is_empty()).then(|| PathBuf::from(path))
}

/// The program `name` (from Debian's `package`) for `test`, or None to
/// skip (see [`require`]).
pub fn tool(name: &str, package: &str, test: &str) -> Option<PathBuf> {
    require(
        find_tool(name),
        &format!("{name} (Debian: {package})"),
        test,
    )
}

/// `mpirun` for `test`, or None to skip (see [`require`]).
pub fn mpirun(test: &str) -> Option<PathBuf> {
    tool("mpirun", "openmpi-bin", test)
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

/// Runs `mpirun -n RANKS packgen ARGS -q --threads THREADS -o NAME` in
/// `dir`, asserts that it succeeded and that the file records that many
/// ranks, and reads the file.
pub fn packing_on_ranks(
    mpirun: &Path,
    dir: &Path,
    ranks: usize,
    threads: &str,
    args: &[&str],
    name: &str,
) -> PackingFile {
    let mut cmd = mpi_packgen(mpirun, ranks);
    cmd.args(args)
        .args(["-q", "--threads", threads, "-o", name]);
    let out = run_in(dir, cmd);
    assert!(
        out.status.success(),
        "{args:?} on {ranks} ranks of {threads} threads: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = read(&dir.join(name));
    assert_eq!(file.n_ranks, ranks as u64, "{args:?}: ranks in the file");
    file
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

/// Asserts the same particles and the same trace rows but for their times.
pub fn assert_same_run(a: &PackingFile, b: &PackingFile, what: &str) {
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
