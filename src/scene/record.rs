//! The resolved scene written back as TOML (the output's `scene`
//! attribute), so that a file records exactly what produced it; and read
//! back from a checkpoint's record (`packgen resume`).

use super::*;

impl Scene {
    /// The resolved scene as TOML, every field explicit (stored in the
    /// output), serialised by `toml` from a [`SceneRecord`]. What TOML keys
    /// cannot hold comes first as comment lines: the `--count` the box was
    /// sized for, a sieve table's rows (which `packgen report` reads back),
    /// and a seed above TOML's largest integer (2^63 - 1, which `--seed`
    /// accepts but no TOML scene can give; the `seed` key is then left out).
    pub fn to_toml(&self) -> String {
        let mut comments = String::new();
        if let Some(n) = self.count {
            comments += &format!("{COUNT_RECORD}{n}\n");
        }
        let (mut radius, mut psd, mut psd_clip, mut psd_basis) = (None, None, None, None);
        match &self.sizes {
            SizeDistribution::Mono(r) => radius = Some(*r),
            d if d.table().is_some() => {
                let t = d.table().expect("a table");
                let path = std::path::absolute(&t.path).unwrap_or_else(|_| t.path.clone());
                comments += &format!(
                    "# sieve table (diameter, percent passing): {}\n",
                    t.rows_text()
                );
                psd = Some(format!("table:{}", path.display()));
                psd_basis = Some(t.basis.name());
            }
            d @ SizeDistribution::Poly(p) => {
                psd = Some(d.spec());
                psd_clip = Some([p.lo, p.hi]);
            }
        }
        let axes: String = "xyz"
            .chars()
            .zip(self.periodic)
            .filter(|p| p.1)
            .map(|p| p.0)
            .collect();
        let seed = i64::try_from(self.seed).ok();
        if seed.is_none() {
            comments += &format!("{SEED_RECORD}{} (above TOML's integer range)\n", self.seed);
        }
        let relax = self.algorithm == Algorithm::Relax;
        let record = SceneRecord {
            box_len: self.box_len,
            origin: self.origin,
            radius,
            psd,
            psd_clip,
            psd_basis,
            periodic: if axes.is_empty() { "none".into() } else { axes },
            algorithm: self.algorithm.name(),
            insertion_fraction: self.insertion_fraction,
            min_overlaps: self.min_overlaps,
            overlap_threshold: self.overlap_threshold,
            refill: self.refill,
            target_fraction: self.target_fraction,
            overlap_tolerance: relax.then_some(self.overlap_tolerance),
            max_iterations: relax.then_some(self.max_iterations),
            growth_steps: relax.then_some(self.growth_steps),
            gravity: self.gravity.map(|a| ["x", "y", "z"][a]),
            checkpoint_every: (self.checkpoint_every > 0.0).then_some(self.checkpoint_every),
            best_effort: self.best_effort,
            seed,
            output: self.output.display().to_string(),
        };
        comments + &toml::to_string(&record).expect("a scene record serialises as TOML")
    }

    /// The scene recorded by [`Scene::to_toml`] in `recorded` (a
    /// checkpoint's), with the output, checkpoint file, interval and MPI-IO
    /// hints `top` gives over it (`packgen resume`): what the comment lines hold (a
    /// `--count`, a seed beyond TOML's integers) is taken up too. A sieve
    /// table is read again from its recorded path; when the scene rebuilt
    /// does not record the same as `recorded` (the table changed or is
    /// gone), the error names the key.
    pub fn from_record(recorded: &str, top: SceneInput, options: RunOptions) -> Result<Scene> {
        let mut input = SceneInput::from_toml(recorded)
            .map_err(|m| Error::invalid("scene (recorded in the checkpoint)", m))?;
        let comment = |prefix: &str| {
            recorded
                .lines()
                .find_map(|l| l.strip_prefix(prefix))
                .and_then(|rest| rest.split_whitespace().next())
                .and_then(|n| n.parse::<u64>().ok())
        };
        if let Some(seed) = comment(SEED_RECORD) {
            input.seed = Some(seed);
        }
        let top = SceneInput {
            output: top.output,
            checkpoint: top.checkpoint,
            checkpoint_every: top.checkpoint_every,
            mpiio_hint: top.mpiio_hint,
            ..SceneInput::default()
        };
        let mut scene = Scene::resolve(input.overlaid(top), options)?;
        // The recorded box is already the one the count sized.
        scene.count = comment(COUNT_RECORD);
        match differing_key(recorded, &scene.to_toml()) {
            None => Ok(scene),
            Some(d) => Err(Error::invalid(
                d.field(),
                format!(
                    "the checkpoint's scene records {} but resolves to {} here (a sieve table changed or gone?)",
                    d.then, d.now
                ),
            )),
        }
    }
}

/// The comment line of a `--count`, before the count.
const COUNT_RECORD: &str = "# box sized for count = ";
/// The comment line of a seed TOML cannot hold, before the seed.
const SEED_RECORD: &str = "# seed = ";

/// The keys of a resolved scene, in the order [`Scene::to_toml`] writes
/// them; `None` keys are left out (the scene file's names, see [`SceneInput`]).
#[derive(Serialize)]
struct SceneRecord {
    #[serde(rename = "box")]
    box_len: [f64; 3],
    origin: [f64; 3],
    #[serde(skip_serializing_if = "Option::is_none")]
    radius: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    psd: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    psd_clip: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    psd_basis: Option<&'static str>,
    periodic: String,
    algorithm: &'static str,
    insertion_fraction: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    min_overlaps: Option<u32>,
    overlap_threshold: f64,
    refill: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    target_fraction: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    overlap_tolerance: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    max_iterations: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    growth_steps: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gravity: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    checkpoint_every: Option<f64>,
    best_effort: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<i64>,
    output: String,
}

/// Keys of a recorded scene that a resumed run may change: where the output
/// goes and how often it checkpoints do not change the packing.
const RESUMABLE_KEYS: [&str; 2] = ["output", "checkpoint_every"];

/// A key whose value differs between two recorded scenes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// The scene key (`seed`, `box`, ...).
    pub key: String,
    /// Its value in the first scene (the checkpoint's), as TOML.
    pub then: String,
    /// Its value in the second (this run's).
    pub now: String,
}

impl Difference {
    /// The key as errors name a field: `seed (--seed)`.
    pub fn field(&self) -> String {
        format!("{} (--{})", self.key, self.key.replace('_', "-"))
    }
}

/// The first key (in the order of the first scene, then the second's new
/// ones) whose value differs between two scenes recorded by
/// [`Scene::to_toml`], ignoring the output path and the checkpoint interval;
/// None when they agree. The comment lines (a `--count`, a sieve table's
/// rows, a seed TOML cannot hold) count as the key they describe.
pub fn differing_key(then: &str, now: &str) -> Option<Difference> {
    let parse = |text: &str| -> toml::Table { toml::from_str(text).unwrap_or_default() };
    let comments = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| l.starts_with('#'))
            .map(str::to_string)
            .collect()
    };
    let (a, b) = (parse(then), parse(now));
    let show = |v: Option<&toml::Value>| v.map_or("(not set)".into(), |v| v.to_string());
    let keys = a.keys().chain(b.keys().filter(|k| !a.contains_key(*k)));
    for key in keys {
        if RESUMABLE_KEYS.contains(&key.as_str()) {
            continue;
        }
        let (x, y) = (a.get(key), b.get(key));
        if x != y {
            return Some(Difference {
                key: key.clone(),
                then: show(x),
                now: show(y),
            });
        }
    }
    let (x, y) = (comments(then), comments(now));
    if x != y {
        let line = x
            .iter()
            .chain(&y)
            .find(|l| !(x.contains(l) && y.contains(l)));
        let line = line.map_or("", String::as_str);
        let key = ["count", "seed", "sieve table"]
            .into_iter()
            .find(|k| line.contains(k))
            .map_or("scene", |k| if k == "sieve table" { "psd" } else { k });
        return Some(Difference {
            key: key.into(),
            then: format!("{:?}", x.join(" ")),
            now: format!("{:?}", y.join(" ")),
        });
    }
    None
}
