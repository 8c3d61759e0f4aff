//! The command line: options that mirror the scene keys, merged over a scene
//! file (or the embedded default scene), the subcommands (`plan`, `report`,
//! `export`, `resume`), and the top-level entry the binary calls. Only rank
//! 0 prints.

use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::scene::{parse_list, RunOptions, Scene, SceneInput, DEFAULT_SCENE};
use clap::Parser;
use std::path::PathBuf;

mod commands;
use commands::{export_with, plan_with, report_with, resume_with};
pub use commands::{ExportCli, PlanCli, ReportCli, ResumeCli};

const AFTER_HELP: &str = "\
Every option overrides the same key of the scene file (keys are the option names with
'_' for '-': box, origin, radius, psd, psd_clip, psd_basis, periodic, algorithm,
insertion_fraction, min_overlaps, overlap_threshold, target_fraction, best_effort, seed,
output, refill, overlap_tolerance, max_iterations, count, growth_steps, gravity,
checkpoint_every, checkpoint, mpiio_hint). A relative sieve table path (psd = \"table:FILE.csv\") in a scene file is
relative to the scene file's directory; on the command line, to the working directory.
Without a scene file packgen runs its embedded default scene (the seed report's):

    box = [20.0, 20.0, 20.0]
    radius = 1.0
    algorithm = 2

`packgen plan [SCENE] [options] --ranks N --threads T` sizes a run without running it.
`packgen report FILE.h5` prints a finished packing's trace and writes its plots.
`packgen export FILE.h5 --format lammps|yade|csv|vtk -o OUT` converts a packing for a DEM
code or viewer (see `packgen export --help`).
`packgen resume CHECKPOINT [-o OUT]` continues a killed deletion or relaxation from its
checkpoint alone (see `packgen resume --help`).

Run on many ranks with `mpirun -n N packgen SCENE` (add --bind-to none so each rank can
use several threads). The output is one HDF5 file plus an XDMF sidecar for ParaView.

Checkpoints: `packgen SCENE --checkpoint-every SECONDS` writes the state of the deletion
(algorithms 1, 2, priority: after the first round that ends SECONDS of wall time after the
previous checkpoint) or of the relaxation (after the first such iteration) to OUTPUT.ckpt,
atomically; after a kill, `packgen resume OUTPUT.ckpt` (or `packgen SCENE --resume`,
same scene) continues from it on any number of ranks and writes the same bits as an
uninterrupted run, then removes the checkpoint.
Memory: a scene that would not fit in 90 % of the node's available memory (MemAvailable,
shared by its ranks) is refused before anything is allocated; PACKGEN_MEMORY_GIB=G sets
the node's memory to G GiB instead (a job's limit). A relaxation with room for its spheres
but not for its candidate lists runs without them: the same particles, more slowly.
Exit status: 0 done, 2 bad input, 3 target not reached, 1 other failure.";

/// Generate a random packing of non-overlapping spheres for DEM.
#[derive(Debug, Parser)]
#[command(name = "packgen", version, about, after_help = AFTER_HELP, allow_negative_numbers = true)]
pub struct Cli {
    /// Scene file (TOML). Without it the embedded default scene runs.
    pub scene: Option<PathBuf>,
    /// Box edge lengths; the box spans [origin, origin + box].
    #[arg(long = "box", value_name = "LX,LY,LZ", allow_hyphen_values = true)]
    pub box_len: Option<String>,
    /// Lower corner of the box [default: 0,0,0].
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub origin: Option<String>,
    /// Radius of every sphere (monodisperse) [default: 1].
    #[arg(long, value_name = "R")]
    pub radius: Option<f64>,
    /// Size distribution of radii: uniform:RMIN,RMAX | normal:MEAN,SD (truncated to
    /// positive) | lognormal:MEDIAN,SIGMA | discrete:R1@W1,R2@W2,... (number fractions)
    /// | table:FILE.csv (a sieve curve: rows of diameter, cumulative percent passing;
    /// log-linear between rows; see --psd-basis). Unbounded laws are cut 4 standard
    /// deviations out unless --psd-clip is given.
    #[arg(long, value_name = "SPEC", allow_hyphen_values = true)]
    pub psd: Option<String>,
    /// What the percentages of a sieve table (--psd table:FILE) count: mass (what a
    /// sieve weighs) or number [default: mass].
    #[arg(long, value_name = "mass|number")]
    pub psd_basis: Option<String>,
    /// Keep only radii in [RMIN, RMAX].
    #[arg(long, value_name = "RMIN,RMAX", allow_hyphen_values = true)]
    pub psd_clip: Option<String>,
    /// Periodic axes: a subset of xyz, or none (walls: every sphere lies inside the box)
    /// [default: none].
    #[arg(long, value_name = "AXES")]
    pub periodic: Option<String>,
    /// 1 (keep in order, delete what overlaps), 2 (delete the most overlapped first),
    /// priority (keep the least overlapped first: 0.39 at F = 30, but slow: about 2.4 µs
    /// per candidate per core at scale, 17 s on one core for 1e5 spheres where relax
    /// takes under 4 s; use it below about 1e5 spheres, and relax for more or above 0.40), or
    /// relax (place the
    /// spheres a target needs, then push them apart) [default: 2; relax for targets
    /// above 0.30, or when deletion ends below the target]. Algorithm 1 is the fastest.
    #[arg(long, value_name = "1|2|priority|relax")]
    pub algorithm: Option<String>,
    /// Sum of candidate volumes / box volume [default: 5 for algorithms 1 and 2, 30 for
    /// priority: near each one's best packing at a moderate cost; see README].
    #[arg(long, value_name = "F")]
    pub insertion_fraction: Option<f64>,
    /// Algorithm 2's starting overlap-count threshold [default: the largest count present].
    #[arg(long, value_name = "M")]
    pub min_overlaps: Option<i64>,
    /// Overlap tolerated between kept spheres, as a fraction of the smaller radius, in
    /// [0, 1] [default: 0].
    #[arg(long, value_name = "T")]
    pub overlap_threshold: Option<f64>,
    /// Delete random spheres down to this packing fraction; if deletion ends below it,
    /// fail (exit 3) unless --best-effort.
    #[arg(long, value_name = "PHI")]
    pub target_fraction: Option<f64>,
    /// Write the packing even when the target fraction is not reached.
    #[arg(long)]
    pub best_effort: bool,
    /// Random seed: the packing is a pure function of scene and seed [default: 1].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Output HDF5 file; an XDMF sidecar goes next to it [default: packing.h5].
    #[arg(short, long, value_name = "FILE.h5")]
    pub output: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Print nothing but errors.
    #[arg(short, long)]
    pub quiet: bool,
    /// Refill: random sequential addition into the empty space after deletion, with N
    /// attempts per cell [default: 0, no refill].
    #[arg(long, value_name = "N")]
    pub refill: Option<i64>,
    /// Relaxation: largest overlap accepted, relative to the smaller radius [default: 1e-6].
    #[arg(long, value_name = "TOL")]
    pub overlap_tolerance: Option<f64>,
    /// Relaxation: iterations before giving up (then exit 3 unless --best-effort)
    /// [default: 200000].
    #[arg(long, value_name = "N")]
    pub max_iterations: Option<i64>,
    /// About N spheres: the box volume is N * (mean sphere volume) / phi, phi being the
    /// target fraction, or else the algorithm's usual fraction (0.276 for 1, 0.30 for 2,
    /// 0.39 for priority, at their default insertion fractions). A cube, or --box's
    /// edges used as proportions (--box 2,1,1 --count N: twice as long in x). Met to a
    /// sphere or so when relaxation runs (targets above 0.30); deletion ends a few percent
    /// off for one radius and more for a size distribution (it keeps smaller spheres).
    #[arg(long, value_name = "N")]
    pub count: Option<f64>,
    /// Relaxation: grow the spheres to their radii in N steps, an integer in [0, 1000000];
    /// more steps is a slower growth and a denser jam (the spheres are shaken at random
    /// while they grow), 0 places them at their final radii [default: 0 up to a target
    /// of 0.625 (0.60 with a wall), 25 up to 0.64, 200 up to 0.655, more above].
    #[arg(long, value_name = "N")]
    pub growth_steps: Option<i64>,
    /// Relaxation: let the spheres settle under gravity onto the lower wall of AXIS (x, y
    /// or z; the box needs walls along it) before the overlaps are removed: a bed with a
    /// free surface; the summary gives its bulk packing fraction and height.
    #[arg(long, value_name = "AXIS")]
    pub gravity: Option<String>,
    /// Threads per rank, 1 to 1024 [default: RAYON_NUM_THREADS, or the node's cores
    /// shared among its ranks (2 ranks on 8 cores: 4 each)].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Deletion and relaxation: write a checkpoint after the first deletion round or
    /// relaxation iteration that ends SECONDS of wall time after the previous
    /// checkpoint (or the start of the stage), a number in [0, 1e9]
    /// (e.g. 600 or 0.5; 0: none) [default: 0]. A run killed later (a scheduler's time
    /// limit) continues from it with `packgen resume CHECKPOINT`.
    #[arg(long, value_name = "SECONDS", allow_hyphen_values = true)]
    pub checkpoint_every: Option<String>,
    /// Deletion and relaxation: the checkpoint file written by --checkpoint-every and read by
    /// --resume [default: the output path + .ckpt].
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Continue a deletion or relaxation from its checkpoint (--checkpoint) instead of starting
    /// it: give the same scene and options (-o, --force, -q, --threads,
    /// --checkpoint-every, --mpiio-hint and the rank count may differ; any other key
    /// that differs is refused, exit 2). The output is the same bits as an uninterrupted run's.
    /// `packgen resume CHECKPOINT` does the same without the scene.
    #[arg(long)]
    pub resume: bool,
    /// An MPI-IO hint for the collective write of the packing and of the checkpoints
    /// (repeatable; scene key mpiio_hint = ["KEY=VALUE", ...] or a [mpiio_hint] table),
    /// e.g. striping_factor=8, striping_unit=4194304, cb_nodes=4, romio_cb_write=enable.
    /// KEY and VALUE are non-empty printable ASCII, no '=' or space in KEY, at most
    /// MPI_MAX_INFO_KEY - 1 and MPI_MAX_INFO_VAL - 1 bytes. MPI ignores keys it does not
    /// know. One rank (a plain packgen, mpirun -n 1) writes with the serial HDF5 driver:
    /// the hints are accepted, ignored, and a note says so. No hint changes a bit written.
    #[arg(long = "mpiio-hint", value_name = "KEY=VALUE")]
    pub mpiio_hint: Vec<String>,
}

/// Repeated `--mpiio-hint`s as a scene value (checked by the scene); None
/// when none is given, so that a scene file's hints stay.
fn mpiio_hint(given: &[String]) -> Option<crate::scene::HintsInput> {
    (!given.is_empty()).then(|| crate::scene::HintsInput::List(given.to_vec()))
}

/// `--checkpoint-every SECONDS` as a scene value (checked by the scene).
fn checkpoint_every(text: Option<&str>) -> Result<Option<crate::scene::Number>> {
    text.map(|t| {
        t.trim()
            .parse::<f64>()
            .map(crate::scene::Number::Float)
            .map_err(|_| {
                Error::invalid(
                    "checkpoint interval (--checkpoint-every)",
                    format!(
                        "must be a number of seconds in [0, {:e}] (0: no checkpoints), got '{t}'",
                        crate::scene::MAX_CHECKPOINT_EVERY
                    ),
                )
            })
    })
    .transpose()
}

impl Cli {
    /// The scene options given on the command line.
    fn scene_input(&self) -> Result<SceneInput> {
        Ok(SceneInput {
            box_len: self
                .box_len
                .as_deref()
                .map(|t| parse_list("box (--box)", t))
                .transpose()?,
            origin: self
                .origin
                .as_deref()
                .map(|t| parse_list("origin (--origin)", t))
                .transpose()?,
            radius: self.radius.map(crate::scene::Number::Float),
            psd: self.psd.clone(),
            psd_basis: self.psd_basis.clone(),
            psd_clip: self
                .psd_clip
                .as_deref()
                .map(|t| parse_list("size clip (--psd-clip)", t))
                .transpose()?,
            periodic: self.periodic.clone(),
            algorithm: self.algorithm.clone().map(crate::scene::TextOrNumber::Text),
            insertion_fraction: self.insertion_fraction.map(crate::scene::Number::Float),
            min_overlaps: self.min_overlaps,
            overlap_threshold: self.overlap_threshold.map(crate::scene::Number::Float),
            target_fraction: self.target_fraction.map(crate::scene::Number::Float),
            best_effort: self.best_effort.then_some(true),
            seed: self.seed,
            output: self.output.clone(),
            refill: self.refill,
            overlap_tolerance: self.overlap_tolerance.map(crate::scene::Number::Float),
            max_iterations: self.max_iterations,
            count: self.count.map(crate::scene::Number::Float),
            growth_steps: self.growth_steps,
            gravity: self.gravity.clone(),
            checkpoint_every: checkpoint_every(self.checkpoint_every.as_deref())?,
            checkpoint: self.checkpoint.clone(),
            mpiio_hint: mpiio_hint(&self.mpiio_hint),
        })
    }

    /// The resolved scene: file (or default) overlaid with the options.
    pub fn scene(&self) -> Result<Scene> {
        self.scene_with(RunOptions {
            force: self.force,
            quiet: self.quiet,
            resume: self.resume,
            resume_from: None,
        })
    }

    /// The resolved scene with `options` instead of the command line's.
    fn scene_with(&self, options: RunOptions) -> Result<Scene> {
        let base = match &self.scene {
            Some(path) => SceneInput::from_file(path)?,
            None => SceneInput::from_toml(DEFAULT_SCENE).expect("the default scene parses"),
        };
        let input = base.overlaid(self.scene_input()?);
        Scene::resolve(input, options)
    }
}

/// Parses `args`, runs, and returns the exit status. Errors are printed by
/// rank 0 only; every rank returns the same status.
pub fn main_with(args: Vec<String>, comm: &dyn Comm) -> i32 {
    if args.get(1).map(String::as_str) == Some("report") {
        return report_with(&args[1..], comm);
    }
    if args.get(1).map(String::as_str) == Some("export") {
        return export_with(&args[1..], comm);
    }
    if args.get(1).map(String::as_str) == Some("plan") {
        return plan_with(&args[1..], comm);
    }
    if args.get(1).map(String::as_str) == Some("resume") {
        return resume_with(&args[1..], comm);
    }
    let cli = match Cli::try_parse_from(&args) {
        Ok(cli) => cli,
        Err(e) => return print_clap_error(e, comm),
    };
    exit_status(run_cli(&cli, comm), comm)
}

/// The exit status of a run (its error printed once, or by the rank that
/// failed alone, which then ends every rank).
fn exit_status(run: Result<()>, comm: &dyn Comm) -> i32 {
    match run {
        Ok(()) => 0,
        Err(e) if e.is_local() && comm.size() > 1 => {
            // The other ranks wait for this one in some collective: say it
            // here and end them all, rather than hang.
            print_error(&e);
            comm.abort(e.exit_code())
        }
        Err(e) => {
            if comm.rank() == 0 {
                print_error(&e);
            }
            e.exit_code()
        }
    }
}

/// Prints `packgen: error: {message}` on standard error in one write, so
/// that nothing else written to the same pipe (other ranks, mpirun's own
/// abort notice) can land inside the line: `eprintln!` writes each piece of
/// its format on its own.
pub(crate) fn print_error(message: impl std::fmt::Display) {
    use std::io::Write;
    let line = format!("packgen: error: {message}\n");
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// Prints a parse error as one line (help and version as they are) on rank 0.
fn print_clap_error(e: clap::Error, comm: &dyn Comm) -> i32 {
    if comm.rank() == 0 {
        use clap::error::ErrorKind;
        match e.kind() {
            ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
                let _ = e.print();
            }
            _ => {
                let text = e.to_string();
                let first = text.lines().next().unwrap_or("invalid arguments");
                print_error(first.trim_start_matches("error: ").trim());
            }
        }
    }
    e.exit_code()
}

/// The most threads a rank may start: far beyond any node's cores, and
/// small enough that a typo does not start a hundred thousand threads.
const MAX_THREADS: usize = 1024;

fn run_cli(cli: &Cli, comm: &dyn Comm) -> Result<()> {
    check_threads(cli.threads)?;
    let scene = cli.scene()?;
    start_threads(cli.threads, comm)?;
    crate::run::run(&scene, comm).map(|_| ())
}

/// `--threads` within [1, MAX_THREADS].
fn check_threads(threads: Option<usize>) -> Result<()> {
    match threads.filter(|n| !(1..=MAX_THREADS).contains(n)) {
        Some(n) => Err(Error::invalid(
            "threads (--threads)",
            format!("{n} is not between 1 and {MAX_THREADS}"),
        )),
        None => Ok(()),
    }
}

/// Starts the rayon pool with `threads` per rank, or the node's cores
/// shared among its ranks.
fn start_threads(threads: Option<usize>, comm: &dyn Comm) -> Result<()> {
    // Several ranks on one node share its cores rather than each starting
    // a thread per core (the bits do not depend on the thread count).
    let ranks_here = comm.ranks_on_node();
    let shared = (ranks_here > 1 && std::env::var_os("RAYON_NUM_THREADS").is_none()).then(|| {
        // (Not rayon's count: asking for it would start the global pool.)
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        (cores / ranks_here).max(1)
    });
    if let Some(n) = threads.or(shared) {
        // The global pool, not `install`: the stages must stay on the thread
        // that talks to the other ranks.
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| Error::invalid("threads (--threads)", e.to_string()))?;
    }
    Ok(())
}
