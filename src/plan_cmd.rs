//! `packgen plan SCENE [--ranks N] [--threads T]`: a dry run that sizes a
//! run before it starts and allocates nothing big.
//!
//! It builds the run's cell grid and asks the run's own sizing functions
//! ([`crate::run::insert_size`], [`crate::run::relax_need`],
//! [`crate::run::check_memory_against`], with
//! [`crate::run::deletion_bytes_per_candidate`] and
//! [`crate::relax::bytes_per_sphere`]) for the candidates and the memory
//! per rank, so the plan and the run's refusal are one computation: a scene
//! the plan accepts passes the run's check on ranks that see the same
//! memory, and a scene it refuses is refused with the run's message (exit 2).
//!
//! Wall times are estimates from the per-operation costs below, measured on
//! one core, for the rank with the most planes, divided by the threads per
//! rank (perfect thread scaling, one core per rank, messages and the write
//! not counted). Rounds and iterations depend on the
//! packing as it forms and are not estimated.

use crate::error::{Error, Result};
use crate::grid::CellGrid;
use crate::insert::InsertParams;
use crate::plan::Plan;
use crate::run::{self, MemoryNeed};
use crate::scene::{Algorithm, Scene};

// Per-operation costs on one core of this machine (2 GHz Xeon), from whole
// runs with `--threads 1` at radius 0.001, insertion fraction 5 (30 for
// priority), walls, 2026-12-18, and 2026-12-20 for algorithms 1 and 2
// (README, "Deletion at scale"). The benches' 10^5-candidate figures are
// lower: at scale the candidates no longer fit in the caches.

/// Insertion, ns per candidate: 2.09 s for 1.68e7 candidates, 0.84 s for
/// 7.16e6 (2026-12-18); since the counts need no draws (2026-12-24) 0.47 s
/// for 1.68e7, 4.5 s for 1.68e8, and 45.8 s for the 8.39e8 of each of 2
/// ranks at 1.68e9 (55 ns).
pub const INSERT_NS_PER_CANDIDATE: f64 = 55.0;
/// Algorithm 1, ns per candidate: 7.36 s for 1.68e7 candidates (box
/// 0.2413, `1be45ca`); 386.1 s for the 8.39e8 of each of 2 ranks at 1.68e9
/// (460 ns); 361.9 s with half the bands (`83d11f8`, 431 ns).
pub const GREEDY_NS_PER_CANDIDATE: f64 = 440.0;
/// Algorithm 2, ns per candidate: 61.5 s for 1.68e7 candidates (box
/// 0.2413, `1be45ca`); since the rounds decide in priority order (`8e33936`,
/// 2 ranks of one thread), 16.6 s, 177.0 s and 1483.8 s of deletion for
/// the fullest rank's share of 1.68e7, 1.68e8 and 1.68e9 candidates (about
/// 1 980, 2 110 and 1 770 ns).
pub const MIN_OVERLAPS_NS_PER_CANDIDATE: f64 = 2_000.0;
/// Priority, ns per candidate: 100.2 s for 7.16e6 candidates (box 0.1,
/// F = 30, `7760a0e`); 16.8 s since each row counts its own degree by
/// mask bits and the least test stops at the first lesser neighbour
/// (2026-12-25).
pub const PRIORITY_NS_PER_CANDIDATE: f64 = 2_350.0;
/// Relaxation, ns per sphere and iteration: 104.1 s for 223 iterations of
/// 1 018 715 spheres (`--box 1,1,1 --radius 0.0052 --periodic xyz
/// --target-fraction 0.60 --threads 1`).
pub const RELAX_NS_PER_SPHERE_ITERATION: f64 = 460.0;

/// Bytes a halo message carries per candidate: its state byte.
const DELETION_HALO_BYTES_PER_CANDIDATE: f64 = 1.0;
/// Bytes a relaxation halo refresh carries per sphere: its centre.
const RELAX_REFRESH_BYTES_PER_SPHERE: f64 = 24.0;

/// What `packgen plan` is asked: the ranks, threads per rank and the memory
/// each rank has (None: what this machine has available).
#[derive(Debug, Clone)]
pub struct PlanOptions {
    pub ranks: usize,
    pub threads: usize,
    pub memory_per_rank: Option<f64>,
}

/// Which pipeline the scene runs and what it draws.
#[derive(Debug, Clone, PartialEq)]
pub enum Work {
    /// Insert candidates, then delete with `algorithm`.
    Deletion { algorithm: Algorithm },
    /// Insert the spheres a target needs and relax them: `spheres` at the
    /// target, `drawn` inserted; `lists`: with candidate lists (false: they
    /// do not fit in memory, and the run goes without them, more slowly).
    Relaxation {
        spheres: f64,
        drawn: f64,
        lists: bool,
    },
}

/// The figures of a planned run.
#[derive(Debug, Clone)]
pub struct Sizing {
    pub work: Work,
    pub grid: CellGrid,
    pub ranks: usize,
    pub threads: usize,
    /// Fewest and most owned planes a rank gets.
    pub planes_per_rank: (usize, usize),
    /// Fewest ranks the rows per rank allow, and most the planes allow.
    pub usable_ranks: (usize, usize),
    /// Expected candidates (deletion) or drawn spheres (relaxation) per rank.
    pub per_rank: f64,
    /// Expected candidates or drawn spheres in the box.
    pub total: f64,
    /// The memory per rank the run checks (the largest of its checks).
    pub memory: MemoryNeed,
    /// Bytes available per rank the check compares with (None: unknown).
    pub available: Option<f64>,
    /// The ranks this machine's memory was shared by (None: the memory
    /// per rank was given, or not read).
    pub shared_by: Option<usize>,
    /// Bytes one halo message carries to one neighbour, per exchange.
    pub halo_bytes: f64,
    /// Neighbour messages a rank sends per exchange.
    pub neighbours: usize,
    /// Estimated seconds: insertion, then deletion (or relaxation per 1000
    /// iterations).
    pub insert_seconds: f64,
    pub stage_seconds: f64,
    pub max_iterations: u64,
    /// A deletion scene with a target and no algorithm named: the run
    /// relaxes instead when deletion ends below the target.
    pub may_relax: bool,
}

/// Sizes `scene` for `options` without allocating: Err with the run's
/// message (exit 2) when the ranks exceed the planes, a rank's rows or its
/// memory (`options.memory_per_rank`, else what this machine has available).
pub fn plan(scene: &Scene, options: &PlanOptions) -> Result<Sizing> {
    run::check_memory_variable()?;
    let sharing = ranks_sharing_this_machine(options);
    let available = match options.memory_per_rank {
        Some(bytes) => Some(bytes),
        None => run::available_memory().map(|node| node / sharing as f64),
    };
    let mut sizing = size(scene, options, available)?;
    if options.memory_per_rank.is_none() {
        sizing.shared_by = Some(sharing);
    }
    Ok(sizing)
}

/// How many of the planned ranks would share this machine's memory, were
/// the run launched here: as many as its cores hold at `threads` each
/// (mpirun and SLURM fill a node's cores first), at least one. The run
/// itself divides its node's memory among the ranks it finds there.
pub fn ranks_sharing_this_machine(options: &PlanOptions) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    options.ranks.min((cores / options.threads.max(1)).max(1))
}

/// The figures for `available` bytes per rank (None: memory not checked),
/// refusing in the run's order: relaxation's memory, the id layout, the
/// candidates per cell, the rows per rank, the insertion's memory, the
/// planes.
pub fn size(scene: &Scene, options: &PlanOptions, available: Option<f64>) -> Result<Sizing> {
    let ranks = options.ranks;
    if ranks == 0 {
        return Err(Error::invalid("ranks (--ranks)", "must be at least 1"));
    }
    let check = |need: &MemoryNeed| match available {
        Some(avail) => run::check_memory_against(need, avail),
        None => Ok(()),
    };
    let threads = options.threads.max(1);
    let relaxing = scene.algorithm == Algorithm::Relax;
    let (cell_diameter, fraction, relax_spheres) = match (relaxing, scene.target_fraction) {
        (true, Some(target)) => {
            let (expected, fraction) = run::relax_draw(scene, target);
            (run::relax_cell_diameter(scene), fraction, Some(expected))
        }
        _ => (2.0 * scene.sizes.r_max(), scene.insertion_fraction, None),
    };
    let grid = CellGrid::new(scene.origin, scene.box_len, scene.periodic, cell_diameter);
    let params = InsertParams {
        seed: scene.seed,
        sizes: &scene.sizes,
        insertion_fraction: fraction,
    };
    // A relaxation whose candidate lists do not fit runs without them.
    let relax_check = relax_spheres.map(|expected| {
        let target = scene.target_fraction.expect("relaxation has a target");
        let spheres = expected * fraction / target;
        let with = run::relax_need(scene, spheres, ranks, true);
        match check(&with) {
            Ok(()) => (with, true),
            Err(_) => (run::relax_need(scene, spheres, ranks, false), false),
        }
    });
    let lists = relax_check.as_ref().is_none_or(|c| c.1);
    // A deletion whose level search does not fit runs on the single grid.
    let choices = match relax_spheres {
        Some(_) => vec![crate::relax::bytes_per_sphere_of(&scene.sizes, lists)],
        None => run::deletion_bytes_choices(scene),
    };
    let per_item = *choices
        .iter()
        .find(|&&b| {
            run::insert_size(&grid, &params, b, ranks).is_ok_and(|s| check(&s.memory).is_ok())
        })
        .unwrap_or(choices.last().expect("a figure"));
    let relax_check = relax_check.map(|c| c.0);
    if let Some(need) = &relax_check {
        check(need)?;
    }
    let inserted = run::insert_size(&grid, &params, per_item, ranks)?;
    check(&inserted.memory)?;
    Plan::new(grid.clone(), 0, ranks)?;
    let memory = match relax_check {
        Some(r) if r.bytes_per_rank >= inserted.memory.bytes_per_rank => r,
        _ => inserted.memory.clone(),
    };
    let planes = grid.planes();
    let per_plane = inserted.candidates / planes as f64;
    let halo_bytes = match relax_spheres {
        Some(_) => per_plane * RELAX_REFRESH_BYTES_PER_SPHERE,
        None => per_plane * DELETION_HALO_BYTES_PER_CANDIDATE,
    };
    let neighbours = run::neighbour_ranks(&grid, ranks);
    let per_rank = inserted.per_rank;
    // The slowest rank sets the wall time: the one with the most planes.
    let fullest = inserted.candidates * run::owned_share(&grid, ranks);
    let core = |ns: f64| fullest * ns * 1e-9 / threads as f64;
    let (work, stage_seconds) = match relax_spheres {
        Some(expected) => (
            Work::Relaxation {
                spheres: expected,
                drawn: inserted.candidates,
                lists,
            },
            core(RELAX_NS_PER_SPHERE_ITERATION) * 1000.0,
        ),
        None => (
            Work::Deletion {
                algorithm: scene.algorithm,
            },
            core(match scene.algorithm {
                Algorithm::Greedy => GREEDY_NS_PER_CANDIDATE,
                Algorithm::MinOverlaps => MIN_OVERLAPS_NS_PER_CANDIDATE,
                _ => PRIORITY_NS_PER_CANDIDATE,
            }),
        ),
    };
    let min_ranks = (inserted.candidates / run::MAX_ROWS_PER_RANK)
        .ceil()
        .max(1.0) as usize;
    Ok(Sizing {
        work,
        ranks,
        threads,
        planes_per_rank: (planes / ranks, planes.div_ceil(ranks)),
        usable_ranks: (min_ranks, planes),
        per_rank,
        total: inserted.candidates,
        memory,
        available,
        shared_by: None,
        halo_bytes,
        neighbours,
        insert_seconds: core(INSERT_NS_PER_CANDIDATE),
        stage_seconds,
        max_iterations: scene.max_iterations,
        may_relax: !relaxing && scene.target_fraction.is_some() && !scene.algorithm_given,
        grid,
    })
}

fn gib(bytes: f64) -> f64 {
    bytes / 2f64.powi(30)
}

impl Sizing {
    /// The plan as a user reads it: one `name  value` line per figure.
    pub fn text(&self) -> String {
        let g = &self.grid;
        let mut out = String::from("plan\n");
        let mut line = |k: &str, v: String| out += &format!("  {k:<22} {v}\n");
        let pipeline = match &self.work {
            Work::Deletion { algorithm } => {
                format!("insert, delete (algorithm {})", algorithm.name())
            }
            Work::Relaxation { .. } => "insert, delete to the target, relax".to_string(),
        };
        line("pipeline", pipeline);
        line(
            "grid cells",
            format!(
                "{} x {} x {} = {} (edge {:.4})",
                g.n[0],
                g.n[1],
                g.n[2],
                g.cells(),
                g.h[g.slab_axis()]
            ),
        );
        line(
            "cell planes",
            format!("{} along {}", g.planes(), ["x", "y", "z"][g.slab_axis()]),
        );
        line(
            "ranks",
            format!("{} x {} thread(s)", self.ranks, self.threads),
        );
        line(
            "planes per rank",
            format!("{} to {}", self.planes_per_rank.0, self.planes_per_rank.1),
        );
        line(
            "usable ranks",
            format!("{} to {}", self.usable_ranks.0, self.usable_ranks.1),
        );
        let item = match &self.work {
            Work::Deletion { .. } => "candidates",
            Work::Relaxation { .. } => "spheres",
        };
        line(&format!("{item} total"), format!("{:.4e}", self.total));
        line(
            &format!("{item} per rank"),
            format!("{:.4e}", self.per_rank),
        );
        if let Work::Relaxation { spheres, lists, .. } = &self.work {
            line("spheres at target", format!("{spheres:.4e}"));
            if !lists {
                line(
                    "candidate lists",
                    "off: with them the spheres would not fit in memory (the same particles, more slowly than the time below)".into(),
                );
            }
        }
        line(
            "peak memory per rank",
            format!(
                "{:.4e} bytes ({:.2} GiB): {:.1} bytes per {} for the {:.4e} the fullest rank holds (halos included), and {:.0} MB of program and libraries",
                self.memory.bytes_per_rank,
                gib(self.memory.bytes_per_rank),
                self.memory.per_item,
                &item[..item.len() - 1],
                self.memory.held,
                run::BASE_BYTES_PER_RANK / 1e6
            ),
        );
        line(
            "memory available",
            match (self.available, self.shared_by) {
                (Some(a), Some(n)) if n > 1 => format!(
                    "{:.2} GiB per rank: this machine's, shared by the {n} ranks its cores hold (--mem-per-rank for other nodes; the run refuses above 90 %)",
                    gib(a)
                ),
                (Some(a), _) => format!("{:.2} GiB per rank (the run refuses above 90 %)", gib(a)),
                (None, _) => "unknown (not checked)".to_string(),
            },
        );
        line(
            "halo per exchange",
            format!(
                "{:.4e} bytes to each of {} neighbour(s)",
                if self.neighbours == 0 {
                    0.0
                } else {
                    self.halo_bytes
                },
                self.neighbours
            ),
        );
        match &self.work {
            Work::Deletion { .. } => {
                line(
                    "rounds",
                    "not estimated (one halo exchange per round)".into(),
                );
                line(
                    "time insert",
                    format!("{:.3e} s (estimate)", self.insert_seconds),
                );
                line(
                    "time delete",
                    format!("{:.3e} s (estimate)", self.stage_seconds),
                );
                line(
                    "time total",
                    format!(
                        "{:.3e} s (estimate, write not counted)",
                        self.insert_seconds + self.stage_seconds
                    ),
                );
                if self.may_relax {
                    line(
                        "note",
                        "if deletion ends below the target the run relaxes instead: plan that with --algorithm relax".into(),
                    );
                }
            }
            Work::Relaxation { .. } => {
                line(
                    "iterations",
                    format!("not estimated (at most {})", self.max_iterations),
                );
                line(
                    "time insert",
                    format!("{:.3e} s (estimate)", self.insert_seconds),
                );
                line(
                    "time relax",
                    format!(
                        "{:.3e} s per 1000 iterations (estimate)",
                        self.stage_seconds
                    ),
                );
                line(
                    "time at most",
                    format!(
                        "{:.3e} s (estimate, at {} iterations)",
                        self.insert_seconds
                            + self.stage_seconds * self.max_iterations as f64 / 1000.0,
                        self.max_iterations
                    ),
                );
            }
        }
        out
    }
}

#[cfg(test)]
mod tests;
