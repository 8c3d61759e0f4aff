//! The scene: what the user asks for, from a TOML file and the command line,
//! validated into one resolved [`Scene`] before any work starts. Every error
//! names the field and the allowed range.

use crate::error::{Error, Result};
use crate::psd::{Basis, SizeDistribution};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod hints;
mod record;
mod resolve;
pub use hints::HintsInput;
pub use record::{differing_key, Difference};
pub(crate) use resolve::check_output;
pub use resolve::{parse_list, parse_periodic, MAX_CHECKPOINT_EVERY};
#[cfg(test)]
mod tests;

/// The scene `packgen` runs with no arguments: the seed report's.
pub const DEFAULT_SCENE: &str = r#"# The seed report's scene: a 20 x 20 x 20 box of radius-1 spheres, algorithm 2
# (the default algorithm).
box = [20.0, 20.0, 20.0]
radius = 1.0
seed = 1
output = "packing.h5"
"#;

/// Targets above this send a scene without an explicit algorithm straight
/// to relaxation (algorithms 1 and 2 end near 0.27-0.30).
pub const AUTO_RELAX_ABOVE: f64 = 0.30;

/// Largest packing fraction equal spheres can reach (face-centred cubic).
pub const KEPLER: f64 = 0.740_480_489_693_061;

/// The deletion algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algorithm {
    /// Seed algorithm 1: keep in priority order, delete what overlaps.
    Greedy,
    /// Seed algorithm 2: delete the most overlapped first.
    MinOverlaps,
    /// Keep the least overlapped first (minimum-degree greedy).
    Priority,
    /// Place the spheres the target needs, then remove their overlaps.
    Relax,
}

impl Algorithm {
    /// Parses `1`, `2`, `priority` or `relax`.
    pub fn parse(text: &str) -> Result<Self> {
        match text.trim() {
            "1" => Ok(Algorithm::Greedy),
            "2" => Ok(Algorithm::MinOverlaps),
            "priority" => Ok(Algorithm::Priority),
            "relax" => Ok(Algorithm::Relax),
            other => Err(Error::invalid(
                "algorithm (--algorithm)",
                format!("unknown algorithm '{other}'; allowed: 1, 2, priority, relax"),
            )),
        }
    }

    /// The name written to the output.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Greedy => "1",
            Algorithm::MinOverlaps => "2",
            Algorithm::Priority => "priority",
            Algorithm::Relax => "relax",
        }
    }

    /// Default insertion fraction: near the best final packing fraction of
    /// the algorithm on the seed's scene (measured, see README).
    pub fn default_insertion_fraction(self) -> f64 {
        match self {
            Algorithm::Greedy => 5.0,
            Algorithm::MinOverlaps => 5.0,
            Algorithm::Priority => 30.0,
            // Relaxation draws what the target needs (see `run`).
            Algorithm::Relax => 0.0,
        }
    }

    /// Default refill attempts per cell (0: no refill stage).
    pub fn default_refill(self) -> u32 {
        match self {
            Algorithm::Greedy | Algorithm::MinOverlaps | Algorithm::Priority | Algorithm::Relax => {
                0
            }
        }
    }
}

/// A number or a string, as a TOML value may give an algorithm.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum TextOrNumber {
    Number(i64),
    Text(String),
}

impl TextOrNumber {
    fn text(&self) -> String {
        match self {
            TextOrNumber::Number(n) => n.to_string(),
            TextOrNumber::Text(s) => s.clone(),
        }
    }
}

/// A float that TOML may also write as an integer.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(untagged)]
pub enum Number {
    Float(f64),
    Int(i64),
}

impl Number {
    fn value(self) -> f64 {
        match self {
            Number::Float(v) => v,
            Number::Int(v) => v as f64,
        }
    }
}

/// The scene as given: every field optional, so a file and the command line
/// can each say part of it. Unknown keys are errors.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneInput {
    #[serde(rename = "box")]
    pub box_len: Option<Vec<Number>>,
    pub origin: Option<Vec<Number>>,
    pub radius: Option<Number>,
    pub psd: Option<String>,
    pub psd_clip: Option<Vec<Number>>,
    /// What a sieve table's percentages count: `mass` (default) or `number`.
    pub psd_basis: Option<String>,
    pub periodic: Option<String>,
    pub algorithm: Option<TextOrNumber>,
    pub insertion_fraction: Option<Number>,
    pub min_overlaps: Option<i64>,
    pub overlap_threshold: Option<Number>,
    pub target_fraction: Option<Number>,
    pub best_effort: Option<bool>,
    pub seed: Option<u64>,
    pub output: Option<PathBuf>,
    pub refill: Option<i64>,
    pub overlap_tolerance: Option<Number>,
    pub max_iterations: Option<i64>,
    /// About this many spheres: sizes the box (`box` gives its proportions).
    pub count: Option<Number>,
    pub growth_steps: Option<i64>,
    /// Relaxation: settle under gravity towards the lower wall of this
    /// axis (`x`, `y` or `z`).
    pub gravity: Option<String>,
    /// Deletion and relaxation: a checkpoint every this many seconds of wall
    /// time (0: none).
    pub checkpoint_every: Option<Number>,
    /// Deletion and relaxation: the checkpoint file (default: the output + `.ckpt`).
    pub checkpoint: Option<PathBuf>,
    /// MPI-IO hints for the collective write (see the `hints` module).
    pub mpiio_hint: Option<HintsInput>,
}

macro_rules! overlay {
    ($base:ident, $top:ident, $($f:ident),*) => {
        SceneInput { $($f: $top.$f.or($base.$f)),* }
    };
}

impl SceneInput {
    /// Reads a scene file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::SceneFile {
            path: path.to_path_buf(),
            message: format!("cannot read: {e}"),
        })?;
        let mut input = Self::from_toml(&text).map_err(|message| Error::SceneFile {
            path: path.to_path_buf(),
            message,
        })?;
        // A relative sieve table path is relative to the scene file.
        if let Some(file) = input.psd.as_deref().and_then(|s| s.strip_prefix("table:")) {
            let file = Path::new(file.trim());
            if file.is_relative() {
                let dir = path.parent().unwrap_or(Path::new(""));
                input.psd = Some(format!("table:{}", dir.join(file).display()));
            }
        }
        Ok(input)
    }

    /// Parses scene TOML text. The error is one line: the line number
    /// and the parser's message (whose own lines are joined with `: `).
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        toml::from_str(text).map_err(|e: toml::de::Error| {
            let message: Vec<&str> = e
                .message()
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            match e.span() {
                Some(span) => {
                    let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                    format!("line {line}: {}", message.join(": "))
                }
                None => message.join(": "),
            }
        })
    }

    /// `self` with every field `top` sets replaced.
    pub fn overlaid(self, top: SceneInput) -> SceneInput {
        let mut base = self;
        // A radius and a size distribution replace each other across layers.
        if top.psd.is_some() {
            base.radius = None;
        }
        if top.radius.is_some() {
            base.psd = None;
            base.psd_clip = None;
            base.psd_basis = None;
        }
        overlay!(
            base,
            top,
            box_len,
            origin,
            radius,
            psd,
            psd_clip,
            psd_basis,
            periodic,
            algorithm,
            insertion_fraction,
            min_overlaps,
            overlap_threshold,
            target_fraction,
            best_effort,
            seed,
            output,
            refill,
            overlap_tolerance,
            max_iterations,
            count,
            growth_steps,
            gravity,
            checkpoint_every,
            checkpoint,
            mpiio_hint
        )
    }
}

/// Run settings that are not part of the packing itself.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Overwrite an existing output.
    pub force: bool,
    /// No progress or summary.
    pub quiet: bool,
    /// Continue the deletion or relaxation from a checkpoint (`--resume`,
    /// or `packgen resume`; see `crate::delete::checkpoint` and
    /// `crate::relax::checkpoint`).
    pub resume: bool,
    /// The checkpoint a resumed run reads (`packgen resume CHECKPOINT`;
    /// None: the scene's `checkpoint`, as `--resume` reads).
    pub resume_from: Option<PathBuf>,
}

/// A validated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    pub origin: [f64; 3],
    pub box_len: [f64; 3],
    pub periodic: [bool; 3],
    pub sizes: SizeDistribution,
    pub algorithm: Algorithm,
    pub insertion_fraction: f64,
    pub min_overlaps: Option<u32>,
    pub overlap_threshold: f64,
    pub target_fraction: Option<f64>,
    pub best_effort: bool,
    pub seed: u64,
    pub output: PathBuf,
    /// Refill attempts per owned cell after deletion (0: no refill).
    pub refill: u32,
    /// True when the scene named the algorithm (else packgen may switch to
    /// relaxation when deletion cannot reach the target).
    pub algorithm_given: bool,
    /// Relaxation: largest overlap accepted, relative to the smaller radius.
    pub overlap_tolerance: f64,
    /// Relaxation: iterations before giving up.
    pub max_iterations: u64,
    /// The `--count` the box was sized for (see [`crate::sizing`]).
    pub count: Option<u64>,
    /// Relaxation: growth steps to the final radii (0: none; by default
    /// chosen from the target).
    pub growth_steps: u64,
    /// Relaxation: the axis the spheres settle along, towards its lower
    /// wall, before the overlaps are removed (None: no gravity).
    pub gravity: Option<usize>,
    /// Deletion and relaxation: a checkpoint after the first round or
    /// iteration that ends this many seconds of wall time after the
    /// previous one (0: none).
    pub checkpoint_every: f64,
    /// Deletion and relaxation: where the checkpoint is written and resumed from.
    pub checkpoint: PathBuf,
    /// MPI-IO hints (key, value) for the collective writes of the packing
    /// and the checkpoints; not recorded (they change no bit written).
    pub mpiio_hint: Vec<(String, String)>,
    pub options: RunOptions,
}

impl Scene {
    /// The checkpoint a resumed run reads (None: the run starts afresh).
    pub fn resume_from(&self) -> Option<&Path> {
        self.options.resume.then(|| {
            self.options
                .resume_from
                .as_deref()
                .unwrap_or(&self.checkpoint)
        })
    }
}

/// A scene from TOML for the unit tests (overwrite allowed, quiet),
/// panicking when it does not parse or resolve.
#[cfg(test)]
pub(crate) fn for_tests(toml: &str) -> Scene {
    let input = SceneInput::from_toml(toml).expect("scene parses");
    Scene::resolve(
        input,
        RunOptions {
            force: true,
            quiet: true,
            ..Default::default()
        },
    )
    .expect("scene resolves")
}
