//! The subcommands: `packgen plan` (a dry run), `resume` (a deletion or
//! relaxation continued from its checkpoint alone), `report` and `export` (a finished
//! packing's plots and conversions): their options and their runs.

use super::{
    check_threads, checkpoint_every, exit_status, mpiio_hint, print_clap_error, print_error,
    start_threads, Cli, MAX_THREADS,
};
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::scene::{RunOptions, Scene, SceneInput};
use clap::Parser;
use std::path::PathBuf;

const PLAN_AFTER_HELP: &str = "\
Takes the scene and options of a run (see `packgen --help`) and prints, for --ranks ranks
of --threads threads: the cell grid and planes per rank, the usable rank counts, the
candidates (or spheres) and peak memory per rank from the run's own memory check, the halo
bytes per exchange and an estimated wall time from per-operation costs measured by
`cargo bench`. Nothing is inserted or written. Exit status: 0 the run fits, 2 it does not
(the message names the fix: more ranks, a lower insertion fraction, a smaller box).";

/// `packgen plan [SCENE] [options] [--ranks N] [--threads T]`: a dry run.
#[derive(Debug, Parser)]
#[command(
    name = "packgen plan",
    bin_name = "packgen plan",
    version,
    about = "Size a run before it starts: grid, planes, candidates and memory per rank, halo, time.",
    after_help = PLAN_AFTER_HELP
)]
pub struct PlanCli {
    #[command(flatten)]
    pub run: Cli,
    /// Ranks the run will use [default: 1].
    #[arg(long, value_name = "N")]
    pub ranks: Option<usize>,
    /// Memory each rank has, in GiB [default: what this machine has available, shared by
    /// as many of the ranks as its cores hold at --threads each, as when the run starts here].
    #[arg(long, value_name = "GIB")]
    pub mem_per_rank: Option<f64>,
}

impl PlanCli {
    /// The plan's options: ranks, threads per rank, memory per rank.
    pub fn options(&self) -> Result<crate::plan_cmd::PlanOptions> {
        let ranks = self.ranks.unwrap_or(1);
        if ranks == 0 {
            return Err(Error::invalid("ranks (--ranks)", "must be at least 1"));
        }
        let threads = self.run.threads.unwrap_or_else(rayon::current_num_threads);
        if !(1..=MAX_THREADS).contains(&threads) {
            return Err(Error::invalid(
                "threads (--threads)",
                format!("{threads} is not between 1 and {MAX_THREADS}"),
            ));
        }
        let memory_per_rank = match self.mem_per_rank {
            Some(g) if !(g.is_finite() && g > 0.0) => {
                return Err(Error::invalid(
                    "memory per rank (--mem-per-rank)",
                    format!("{g} is not a positive number of GiB"),
                ))
            }
            other => other.map(|g| g * 2f64.powi(30)),
        };
        Ok(crate::plan_cmd::PlanOptions {
            ranks,
            threads,
            memory_per_rank,
        })
    }

    /// The scene the run would resolve, without refusing an existing output.
    pub fn scene(&self) -> Result<Scene> {
        self.run.scene_with(RunOptions {
            force: true,
            quiet: true,
            ..RunOptions::default()
        })
    }
}

const RESUME_AFTER_HELP: &str = "\
Reads the resolved scene, the state and the trace so far from CHECKPOINT (written by
`packgen SCENE --checkpoint-every SECONDS`; no scene file is needed) and continues on this
run's ranks and threads, any number of them: a relaxation from its spheres, a deletion
from its candidates' states (the candidates are drawn again). The packing written is the
same bits as an uninterrupted run's. Later checkpoints go to --checkpoint [default:
CHECKPOINT itself] every --checkpoint-every seconds [default: the checkpoint's interval];
the checkpoints are removed once the packing is written. A relative output path in the
checkpoint's scene is relative to the working directory. Exit status: 0 done, 2 bad input
(a missing, damaged or foreign checkpoint: one line), 3 target not reached, 1 other failure.";

/// `packgen resume CHECKPOINT [-o OUT] ...`: a deletion or relaxation
/// continued from its checkpoint alone.
#[derive(Debug, Parser)]
#[command(
    name = "packgen resume",
    bin_name = "packgen resume",
    version,
    about = "Continue a killed deletion or relaxation from its checkpoint alone, on any number of ranks.",
    after_help = RESUME_AFTER_HELP
)]
pub struct ResumeCli {
    /// A checkpoint written by --checkpoint-every.
    #[arg(value_name = "CHECKPOINT")]
    pub from: PathBuf,
    /// Output HDF5 file [default: the output of the checkpoint's scene].
    #[arg(short, long, value_name = "FILE.h5")]
    pub output: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Print nothing but errors.
    #[arg(short, long)]
    pub quiet: bool,
    /// Threads per rank, 1 to 1024 [default: as for a run].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// The file later checkpoints go to [default: CHECKPOINT].
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Seconds of wall time between checkpoints, a number in [0, 1e9] (0: none)
    /// [default: the interval the checkpoint was written with].
    #[arg(long, value_name = "SECONDS", allow_hyphen_values = true)]
    pub checkpoint_every: Option<String>,
    /// An MPI-IO hint for the collective writes, as for a run (repeatable; see
    /// `packgen --help`). The checkpoint does not record the run's hints.
    #[arg(long = "mpiio-hint", value_name = "KEY=VALUE")]
    pub mpiio_hint: Vec<String>,
}

impl ResumeCli {
    /// The checkpoint's scene with this command's output and checkpoints.
    /// Collective (every rank reads the checkpoint's record).
    pub fn scene(&self, comm: &dyn Comm) -> Result<Scene> {
        let recorded = crate::checkpoint::read_scene(&self.from, comm)?;
        let top = SceneInput {
            output: self.output.clone(),
            checkpoint: Some(self.checkpoint.clone().unwrap_or_else(|| self.from.clone())),
            checkpoint_every: checkpoint_every(self.checkpoint_every.as_deref())?,
            mpiio_hint: mpiio_hint(&self.mpiio_hint),
            ..SceneInput::default()
        };
        let options = RunOptions {
            force: self.force,
            quiet: self.quiet,
            resume: true,
            resume_from: Some(self.from.clone()),
        };
        Scene::from_record(&recorded, top, options)
    }
}

/// `packgen report FILE.h5`: the trace and plots of a finished run.
#[derive(Debug, Parser)]
#[command(
    name = "packgen report",
    version,
    about = "Print a packing's trace and write its plots (SVG and PNG, side by side): overlap and packing fraction against wall time, and the packing-fraction profile along each axis."
)]
pub struct ReportCli {
    /// A packing written by packgen.
    pub file: PathBuf,
    /// Directory for the plots [default: next to the file].
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
}

const EXPORT_AFTER_HELP: &str = "\
Formats:
  lammps  LAMMPS data file for atom_style sphere, LIGGGHTS atom_style granular:
          'N atoms', '1 atom types', the box bounds, then Atoms: id type diameter density x y z
          (atom id k is row k-1 of /particles; --density is the density column [default: 1]).
          The data file holds the box bounds only: give the periodic flags in the input
          script before read_data, p for a periodic axis and f for a wall axis (add walls,
          e.g. fix wall/gran): --periodic xy is `boundary p p f`, none is `boundary f f f`;
          the file's header comments print the line for that file.
  yade    x y z r per line (# header lines), for yade.ymport.text(OUT)
  csv     header x,y,z,r,id, then one row per sphere
  vtk     VTK XML PolyData (.vtp, appended raw binary): vertices with radius and id point data

The file is read in chunks of --chunk-rows rows, so any size exports in bounded memory.
Floats are written in the shortest form that reads back exactly. The output appears
under its name only when complete. Exit status: 0 done, 2 bad input, 1 write failure.";

/// `packgen export FILE.h5 --format F -o OUT`: a packing for a DEM code.
#[derive(Debug, Parser)]
#[command(
    name = "packgen export",
    bin_name = "packgen export",
    version,
    about = "Convert a packing file for LAMMPS/LIGGGHTS, YADE, a CSV reader or VTK.",
    after_help = EXPORT_AFTER_HELP
)]
pub struct ExportCli {
    /// A packing written by packgen.
    pub file: PathBuf,
    /// Output format: lammps, yade, csv or vtk.
    #[arg(long, value_name = "lammps|yade|csv|vtk")]
    pub format: Option<String>,
    /// Output file.
    #[arg(short, long, value_name = "OUT")]
    pub output: Option<PathBuf>,
    /// Particle density written in the lammps data file [default: 1].
    #[arg(long, value_name = "RHO", allow_hyphen_values = true)]
    pub density: Option<String>,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Rows read from the HDF5 file at a time: bounds the memory [default: 1048576].
    #[arg(long, value_name = "N")]
    pub chunk_rows: Option<usize>,
    /// No progress bar (there is one only when stderr is a terminal).
    #[arg(short, long)]
    pub quiet: bool,
}

impl ExportCli {
    /// The export the options ask for (`show_progress` is left to the caller).
    pub fn options(&self) -> Result<crate::export::ExportOptions> {
        use crate::export::{parse_density, Format};
        let format = match &self.format {
            Some(f) => Format::parse(f)?,
            None => {
                return Err(Error::invalid(
                    "format (--format)",
                    format!("missing; allowed: {}", Format::ALLOWED),
                ))
            }
        };
        let output = self.output.clone().ok_or_else(|| {
            Error::invalid("output (-o, --output)", "missing; give the file to write")
        })?;
        let density = match &self.density {
            None => crate::export::DEFAULT_DENSITY,
            Some(_) if format != Format::Lammps => {
                return Err(Error::invalid(
                    "density (--density)",
                    "applies only to --format lammps",
                ))
            }
            Some(d) => parse_density(d)?,
        };
        Ok(crate::export::ExportOptions {
            file: self.file.clone(),
            format,
            output,
            density,
            chunk_rows: self.chunk_rows.unwrap_or(crate::export::DEFAULT_CHUNK_ROWS),
            force: self.force,
            show_progress: false,
        })
    }
}

/// `packgen resume CHECKPOINT ...`: the run of the checkpoint's scene.
pub(super) fn resume_with(args: &[String], comm: &dyn Comm) -> i32 {
    let cli = match ResumeCli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return print_clap_error(e, comm),
    };
    let run = check_threads(cli.threads)
        .and_then(|()| cli.scene(comm))
        .and_then(|scene| {
            start_threads(cli.threads, comm)?;
            crate::run::run(&scene, comm).map(|_| ())
        });
    exit_status(run, comm)
}

/// Reports are serial: rank 0 writes them, the other ranks have nothing to do.
pub(super) fn report_with(args: &[String], comm: &dyn Comm) -> i32 {
    let cli = match ReportCli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return print_clap_error(e, comm),
    };
    if comm.rank() != 0 {
        return 0;
    }
    match crate::report::report(&crate::report::ReportOptions {
        file: cli.file,
        out_dir: cli.out_dir,
    }) {
        Ok(text) => {
            print!("{text}");
            0
        }
        Err(e) => {
            print_error(&e);
            e.exit_code()
        }
    }
}

/// Plans are serial: rank 0 prints, every rank returns the same status.
pub(super) fn plan_with(args: &[String], comm: &dyn Comm) -> i32 {
    let cli = match PlanCli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return print_clap_error(e, comm),
    };
    let planned = cli
        .options()
        .and_then(|o| cli.scene().and_then(|s| crate::plan_cmd::plan(&s, &o)));
    match planned {
        Ok(sizing) => {
            if comm.rank() == 0 {
                print!("{}", sizing.text());
            }
            0
        }
        Err(e) => {
            if comm.rank() == 0 {
                print_error(&e);
            }
            e.exit_code()
        }
    }
}

/// Exports are serial: rank 0 writes the file, the other ranks return.
pub(super) fn export_with(args: &[String], comm: &dyn Comm) -> i32 {
    let cli = match ExportCli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return print_clap_error(e, comm),
    };
    if comm.rank() != 0 {
        return 0;
    }
    let options = cli.options().map(|o| crate::export::ExportOptions {
        show_progress: crate::progress::visible(comm.rank(), cli.quiet),
        ..o
    });
    match options.and_then(|o| crate::export::export(&o)) {
        Ok(_) => 0,
        Err(e) => {
            print_error(&e);
            e.exit_code()
        }
    }
}
