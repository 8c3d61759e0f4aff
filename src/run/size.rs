//! Sizes before anything is allocated: the bytes per candidate or sphere
//! each pipeline holds at its peak, the rows a rank can index, and the
//! refusals (exit 2, naming the fix) when a scene does not fit. `packgen
//! plan` prints the same figures from the same functions. Also what
//! relaxation draws: the first round's margin and the extra rounds that
//! make the drawn volume reach the target ([`relax_insert`]).

use crate::candidates;
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::grid::CellGrid;
use crate::insert::{self, InsertParams};
use crate::measure;
use crate::particles::Particles;
use crate::plan::Plan;
use crate::relax;
use crate::scene::Scene;

/// Bytes per candidate the deletion pipeline holds at its peak, the larger
/// of two moments:
/// * the deletion: the compact store, the state byte, the cell rows (about
///   0.4) and algorithm 2's 16-bit count;
/// * the survivors ([`crate::candidates::Candidates::into_survivors`]): the
///   store compacted to them, their ids, centres and radii, and both cell
///   rows, at [`SURVIVOR_SHARE_AT_F1`] survivors per candidate divided by
///   the insertion fraction `insertion_fraction` (the survivors are built
///   after the store gives up the deleted rows, so at the default fraction
///   they stay below the deletion's peak).
///
/// Measured: 9.5 bytes per candidate per rank at 1.68e9 candidates on 2
/// ranks (README, "Deletion at scale"). Also `packgen plan`'s (one source
/// of truth). `levels`: the conflict search runs on levels of cells
/// ([`deletion_on_levels`]); it then holds
/// [`crate::delete::levels::BYTES_PER_CANDIDATE`] more, counted at its
/// bound (16-bit rows: cells of up to 65 536 candidates).
pub fn deletion_bytes_per_candidate(mono: bool, levels: bool, insertion_fraction: f64) -> f64 {
    let search = if levels && !mono {
        crate::delete::levels::BYTES_PER_CANDIDATE
    } else {
        0.0
    };
    let store = candidates::bytes_per_candidate(mono);
    let deletion = store + 1.0 + 0.5 + 2.0 + search;
    let share = (SURVIVOR_SHARE_AT_F1 / insertion_fraction).min(1.0);
    let sphere = 8.0 + 24.0 + if mono { 0.0 } else { 8.0 };
    let survivors = 1.0 + share * (store + sphere);
    deletion.max(survivors)
}

/// Survivors per candidate times the insertion fraction, a bound from the
/// runs: 0.28 for algorithm 1 and 0.31 for algorithm 2 with one radius, 0.45
/// for algorithm 1 on `lognormal:0.000910,0.25` (151 383 290 of 1 682 488 888
/// candidates at fraction 5; the deletions keep the small spheres rather
/// than the large, so a distribution keeps more of them in number).
pub const SURVIVOR_SHARE_AT_F1: f64 = 0.5;

/// [`deletion_bytes_per_candidate`] for the candidates `scene` draws.
pub fn deletion_bytes_per_candidate_of(scene: &Scene) -> f64 {
    let volume: f64 = scene.box_len.iter().product();
    let candidates = scene.insertion_fraction * volume / scene.sizes.mean_volume();
    let least = crate::delete::levels::least_gain(scene.algorithm);
    let levels = deletion_on_levels(&scene.sizes, candidates, volume, least);
    deletion_bytes_per_candidate(scene.sizes.is_mono(), levels, scene.insertion_fraction)
}

/// The bytes per candidate a deletion is checked against, best first: with
/// the level search when the scene would use one, then on the single grid
/// (the same conflicts, more time, no index).
pub fn deletion_bytes_choices(scene: &Scene) -> Vec<f64> {
    let single =
        deletion_bytes_per_candidate(scene.sizes.is_mono(), false, scene.insertion_fraction);
    let planned = deletion_bytes_per_candidate_of(scene);
    if planned > single {
        vec![planned, single]
    } else {
        vec![single]
    }
}

/// Whether `extra` more bytes on every rank fit the memory available now
/// (the check's 90 %). Collective: every rank takes the same decision.
pub fn extra_fits(extra: f64, comm: &dyn Comm) -> bool {
    let need = comm.max_f64(extra);
    let avail = available_per_rank(comm);
    !avail.is_finite() || need <= 0.9 * avail
}

/// Whether the deletion of about `candidates` of `sizes` in a box of
/// `volume` searches for conflicts on levels of cells: the levels
/// [`crate::levels::Levels::choose_gaining`] picks for the expected counts
/// of each size class (from the distribution's fixed sample) and the
/// algorithm's least gain `least` ([`crate::delete::levels::least_gain`]),
/// as the run picks them from the counts it drew.
pub fn deletion_on_levels(
    sizes: &crate::psd::SizeDistribution,
    candidates: f64,
    volume: f64,
    least: f64,
) -> bool {
    if sizes.is_mono() {
        return false;
    }
    let r_max = sizes.r_max();
    let class = |r: f64| crate::levels::class_of(r_max, r);
    let counts: Vec<u64> = sizes
        .fixed_sample_shares(class(sizes.r_min()) + 1, class)
        .iter()
        .map(|share| (share * candidates).round() as u64)
        .collect();
    crate::levels::Levels::choose_gaining(r_max, &counts, volume, least).len() > 1
}

/// Bytes a rank holds whatever its scene: the program, Open MPI and HDF5
/// (measured: 28 276-29 228 KiB, 29.0-29.9 MB, peak RSS per rank for a 15 000-candidate scene
/// under `mpirun --bind-to none -n 1`, `-n 2` and `-n 4`, 2026-12-18;
/// 18 444 KiB, 18.9 MB, without MPI). Part of every memory need, so that small runs on
/// many ranks are planned within 15 % too (README, "Deletion at scale").
pub const BASE_BYTES_PER_RANK: f64 = 30.0e6;

/// The neighbour ranks each rank exchanges halos with: none on one rank,
/// one on either side of the slab cut (only one for two ranks between
/// walls).
pub fn neighbour_ranks(grid: &CellGrid, ranks: usize) -> usize {
    match ranks {
        0 | 1 => 0,
        2 if !grid.periodic[grid.slab_axis()] => 1,
        _ => 2,
    }
}

/// The share of the box's planes the fullest rank owns (the larger share
/// of an uneven split).
pub fn owned_share(grid: &CellGrid, ranks: usize) -> f64 {
    let planes = grid.planes().max(1);
    planes.div_ceil(ranks.max(1)) as f64 / planes as f64
}

/// The share of the box's candidates or spheres the fullest rank holds:
/// its owned planes and one halo plane per neighbour rank.
pub fn held_share(grid: &CellGrid, ranks: usize) -> f64 {
    let planes = grid.planes().max(1);
    let held = planes.div_ceil(ranks.max(1)) + neighbour_ranks(grid, ranks);
    (held as f64 / planes as f64).min(1.0)
}

/// The environment variable that sets the memory available on a node, in
/// GiB, instead of `MemAvailable` (a job's memory limit, which
/// `/proc/meminfo` does not show; the tests of what a scene does when
/// memory is short).
pub const MEMORY_VARIABLE: &str = "PACKGEN_MEMORY_GIB";

/// `PACKGEN_MEMORY_GIB`, when it is set to a positive number.
fn memory_override() -> Option<f64> {
    let value = std::env::var(MEMORY_VARIABLE).ok()?;
    value
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|g| *g > 0.0 && g.is_finite())
}

/// Refuses a `PACKGEN_MEMORY_GIB` that is set but not a positive number of
/// GiB.
pub fn check_memory_variable() -> Result<()> {
    match std::env::var_os(MEMORY_VARIABLE) {
        Some(v) if memory_override().is_none() => Err(Error::invalid(
            MEMORY_VARIABLE,
            format!(
                "must be a positive number of GiB (the memory of a node), got {:?}",
                v.to_string_lossy()
            ),
        )),
        _ => Ok(()),
    }
}

/// The memory this process sees available: `PACKGEN_MEMORY_GIB` when set,
/// else `MemAvailable`, if readable.
pub fn available_memory() -> Option<f64> {
    if let Some(gib) = memory_override() {
        return Some(gib * 2f64.powi(30));
    }
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// This process's peak resident memory so far (`VmHWM`), if readable.
pub fn peak_resident_memory() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Most candidates one rank may be expected to hold: the compact store
/// indexes a rank's rows in 32 bits, and the margin covers the spread of
/// the Poisson counts (the exact count is checked again after drawing).
pub const MAX_ROWS_PER_RANK: f64 = 0.95 * u32::MAX as f64;

/// Refuses a scene whose expected candidates per rank exceed
/// [`MAX_ROWS_PER_RANK`], naming the number of ranks that would do.
pub fn check_rank_rows(candidates: f64, ranks: usize) -> Result<()> {
    let per_rank = candidates / ranks as f64;
    if per_rank > MAX_ROWS_PER_RANK {
        return Err(Error::invalid(
            "number of ranks",
            format!(
                "about {per_rank:.3e} candidates per rank, more than one rank can index ({MAX_ROWS_PER_RANK:.3e}); use at least {} ranks",
                (candidates / MAX_ROWS_PER_RANK).ceil()
            ),
        ));
    }
    Ok(())
}

/// A memory need found before anything is allocated: what the run's check
/// and `packgen plan` compare with the memory available (one source of truth).
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryNeed {
    /// Bytes per rank at the peak: `held` items at `per_item` bytes and
    /// [`BASE_BYTES_PER_RANK`].
    pub bytes_per_rank: f64,
    /// Candidates or spheres the fullest rank holds, halos included.
    pub held: f64,
    /// Bytes per candidate or sphere held.
    pub per_item: f64,
    /// The option a refusal names.
    pub option: &'static str,
    /// What needs the bytes ("about 1.2e9 candidates").
    pub what: String,
    /// The fix a refusal names.
    pub fix: &'static str,
}

/// What a scene's insertion draws on `ranks` ranks: checked against the id
/// layout, the candidates per cell and the rows per rank.
#[derive(Debug, Clone, PartialEq)]
pub struct InsertSize {
    /// Expected candidates in the box.
    pub candidates: f64,
    /// Expected candidates per rank.
    pub per_rank: f64,
    /// The memory they need at `bytes_per_candidate`.
    pub memory: MemoryNeed,
}

/// The figures [`check_size`] checks, for `ranks` ranks, refusing scenes
/// whose candidates would not fit the id layout or the rows of a rank.
pub fn insert_size(
    grid: &CellGrid,
    params: &InsertParams,
    bytes_per_candidate: f64,
    ranks: usize,
) -> Result<InsertSize> {
    if grid.cells() >= 1u64 << (64 - insert::CELL_SHIFT) {
        return Err(Error::invalid(
            "box (--box)",
            format!(
                "{} cells is more than packgen numbers; use larger spheres or a smaller box",
                grid.cells()
            ),
        ));
    }
    let per_cell = params.mean_per_cell(grid);
    if per_cell > 1e6 {
        return Err(Error::invalid(
            "insertion fraction (--insertion-fraction)",
            format!("{per_cell:.0} candidates per cell (the size ratio is too wide for this insertion fraction); at most 1e6"),
        ));
    }
    let candidates = per_cell * grid.cells() as f64;
    let per_rank = candidates / ranks as f64;
    check_rank_rows(candidates, ranks)?;
    let held = candidates * held_share(grid, ranks);
    Ok(InsertSize {
        candidates,
        per_rank,
        memory: MemoryNeed {
            bytes_per_rank: held * bytes_per_candidate + BASE_BYTES_PER_RANK,
            held,
            per_item: bytes_per_candidate,
            option: "insertion fraction (--insertion-fraction)",
            what: format!("about {candidates:.3e} candidates"),
            fix: "use more ranks, a smaller box or a lower insertion fraction",
        },
    })
}

/// Refuses scenes whose candidates would not fit in memory or in the id
/// layout, before anything is allocated: the first of
/// `bytes_per_candidate` (best first) that fits passes, and the last is
/// the one refused when none does.
pub(super) fn check_size(
    grid: &CellGrid,
    params: &InsertParams,
    bytes_per_candidate: &[f64],
    comm: &dyn Comm,
) -> Result<()> {
    let (last, better) = bytes_per_candidate.split_last().expect("a figure");
    for &bytes in better {
        let size = insert_size(grid, params, bytes, comm.size())?;
        if check_memory(&size.memory, comm).is_ok() {
            return Ok(());
        }
    }
    let size = insert_size(grid, params, *last, comm.size())?;
    check_memory(&size.memory, comm)
}

/// The memory available to one rank as every rank sees it: the least
/// share of its node's `MemAvailable` of any rank (the node's memory
/// divided among the ranks on it; infinite when it cannot be read).
/// Collective.
fn available_per_rank(comm: &dyn Comm) -> f64 {
    // The ranks of one node share its memory.
    let here = comm.ranks_on_node().max(1) as f64;
    comm.min_f64(available_memory().unwrap_or(f64::INFINITY) / here)
}

/// Refuses `need` when it exceeds 90 % of the memory available, naming its
/// option, what needs the bytes and the fix. Every rank takes the same
/// decision: the least memory any rank sees decides.
fn check_memory(need: &MemoryNeed, comm: &dyn Comm) -> Result<()> {
    check_memory_against(need, available_per_rank(comm))
}

/// [`check_memory`] against `avail` bytes per rank (also `packgen plan`'s).
pub fn check_memory_against(need: &MemoryNeed, avail: f64) -> Result<()> {
    let bytes = need.bytes_per_rank;
    if avail.is_finite() && bytes > 0.9 * avail {
        return Err(Error::invalid(
            need.option,
            format!(
                "{} need about {} GiB per rank, more than 90 % of the {} GiB available; {}",
                need.what,
                gib_text(bytes),
                gib_text(avail),
                need.fix
            ),
        ));
    }
    Ok(())
}

/// `bytes` in GiB to three significant figures (at least one decimal), so
/// that a small node's figures are not all "0.1".
fn gib_text(bytes: f64) -> String {
    let gib = bytes / 2f64.powi(30);
    let decimals = (2.0 - gib.abs().max(1e-6).log10().floor()).clamp(1.0, 8.0) as usize;
    format!("{gib:.decimals$}")
}

/// The memory a relaxing scene's `spheres` need on its fullest rank at
/// relaxation's own bytes per sphere, with the candidate lists or without
/// (`lists`; its share of the planes, halos included, on relaxation's
/// grid) and the base every rank holds.
pub fn relax_need(scene: &Scene, spheres: f64, ranks: usize, lists: bool) -> MemoryNeed {
    let per_sphere = relax::bytes_per_sphere_of(&scene.sizes, lists);
    let grid = CellGrid::new(
        scene.origin,
        scene.box_len,
        scene.periodic,
        relax_cell_diameter(scene),
    );
    let held = spheres * held_share(&grid, ranks);
    MemoryNeed {
        bytes_per_rank: held * per_sphere + BASE_BYTES_PER_RANK,
        held,
        per_item: per_sphere,
        option: "target fraction (--target-fraction)",
        what: format!("relaxing about {spheres:.3e} spheres ({per_sphere:.0} bytes per sphere)"),
        fix: "use more ranks, a smaller box, larger spheres or a lower target",
    }
}

/// Whether a relaxing scene's `spheres` fit in memory with the candidate
/// lists (true) or only without them (false); refuses them, before
/// anything is allocated, when they fit neither way. Collective.
pub(super) fn check_relax_size(scene: &Scene, spheres: f64, comm: &dyn Comm) -> Result<bool> {
    if check_memory(&relax_need(scene, spheres, comm.size(), true), comm).is_ok() {
        return Ok(true);
    }
    check_memory(&relax_need(scene, spheres, comm.size(), false), comm).map(|_| false)
}

/// What relaxation draws: the expected spheres at the target, and the
/// insertion fraction drawn (a few standard deviations more than the target
/// needs, so that the random deletion can always stop exactly at it).
pub fn relax_draw(scene: &Scene, target: f64) -> (f64, f64) {
    let expected = target * scene.box_len.iter().product::<f64>() / scene.sizes.mean_volume();
    let fraction = target * (1.0 + 6.0 / expected.max(1.0).sqrt()) + 1e-9;
    (expected, fraction)
}

/// Standard deviations of the drawn volume that an extra insertion round
/// draws beyond the deficit.
pub const ROUND_MARGIN_SDS: f64 = 6.0;

/// The standard deviation, as a fraction of the box, of the volume of the
/// spheres drawn at insertion fraction `fraction`: a Poisson number of
/// draws of mean `n = fraction V / E[v]` holds a volume of standard
/// deviation `sqrt(n E[v²])`, which is `spread sqrt(fraction E[v] / V)` of
/// the box (`spread = sqrt(E[v²]) / E[v]`, [`crate::psd::SizeDistribution::volume_spread`]).
/// For one radius this is the `1 / sqrt(n)` of [`relax_draw`]; a wide
/// distribution's few large spheres make it several times larger.
pub fn drawn_volume_sd(scene: &Scene, fraction: f64) -> f64 {
    let box_volume = scene.box_len.iter().product::<f64>();
    scene.sizes.volume_spread() * (fraction * scene.sizes.mean_volume() / box_volume).sqrt()
}

/// The insertion fraction of an extra round when the spheres drawn so far
/// hold `drawn` of the box and relaxation needs `target`: the deficit plus
/// [`ROUND_MARGIN_SDS`] standard deviations of the volume drawn at the
/// target ([`drawn_volume_sd`]), so that one round almost always suffices.
pub fn round_fraction(scene: &Scene, target: f64, drawn: f64) -> f64 {
    (target - drawn).max(0.0) + ROUND_MARGIN_SDS * drawn_volume_sd(scene, target)
}

/// Relaxation's insertion into `plan`: the first round at `params` (the
/// fraction of [`relax_draw`]), then extra rounds of [`round_fraction`]
/// until the spheres drawn hold at least `target` of the box
/// ([`insert::insert_at_least`]), so the random deletion that follows can
/// always stop at the target. `say` reports each extra round.
pub fn relax_insert(
    scene: &Scene,
    target: f64,
    plan: &Plan,
    params: &InsertParams,
    comm: &dyn Comm,
    say: impl Fn(String),
) -> Result<(Particles, u32)> {
    insert::insert_at_least(
        plan,
        params,
        comm,
        measure::fixed_of(target),
        |round, drawn| {
            let drawn = measure::fraction_of(drawn);
            let more = round_fraction(scene, target, drawn);
            say(format!(
            "insert: the spheres drawn hold {drawn:.4} of the box, less than the target {target}: round {round} draws {more:.4} more"
        ));
            more
        },
    )
}

/// The cell edge relaxation's grid uses (its skin included).
pub fn relax_cell_diameter(scene: &Scene) -> f64 {
    2.0 * scene.sizes.r_max() * (1.0 + relax::RELAX_SKIN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Local;

    /// The fullest rank holds its owned planes (the larger share of an
    /// uneven split) and one halo plane per neighbour rank.
    #[test]
    fn the_fullest_rank_holds_its_planes_and_halos() {
        let grid = |periodic: bool| CellGrid::new([0.0; 3], [40.0, 20.0, 20.0], [periodic; 3], 2.0);
        assert_eq!(held_share(&grid(false), 1), 1.0);
        assert_eq!(held_share(&grid(true), 1), 1.0);
        assert_eq!(held_share(&grid(false), 2), 11.0 / 20.0);
        assert_eq!(held_share(&grid(true), 2), 12.0 / 20.0);
        assert_eq!(held_share(&grid(false), 3), 9.0 / 20.0);
        assert_eq!(held_share(&grid(true), 20), 3.0 / 20.0);
        assert_eq!(held_share(&grid(true), 4), 7.0 / 20.0);
    }

    /// A refusal's figures keep three significant figures, so that a small
    /// node's need and memory do not print alike.
    #[test]
    fn memory_figures_keep_three_significant_figures() {
        let gib = 2f64.powi(30);
        assert_eq!(gib_text(0.1337 * gib), "0.134");
        assert_eq!(gib_text(0.1204 * gib), "0.120");
        assert_eq!(gib_text(gib), "1.00");
        assert_eq!(gib_text(15.76 * gib), "15.8");
        assert_eq!(gib_text(150.0 * gib), "150.0");
    }

    /// The scene: a lognormal so wide (sigma 0.6 in log radius)
    /// that a few large spheres hold most of the volume.
    fn wide(seed: u64) -> Scene {
        crate::scene::for_tests(&format!(
            "box = [3.0, 3.0, 3.0]\npsd = \"lognormal:0.05,0.6\"\nperiodic = \"xyz\"\ntarget_fraction = 0.6\nseed = {seed}\n"
        ))
    }

    /// Relaxation's plan and first-round parameters for `scene` on one process.
    fn first_round(scene: &Scene) -> (Plan, f64) {
        let grid = CellGrid::new(
            scene.origin,
            scene.box_len,
            scene.periodic,
            relax_cell_diameter(scene),
        );
        let fraction = relax_draw(scene, scene.target_fraction.unwrap()).1;
        (Plan::new(grid, 0, 1).unwrap(), fraction)
    }

    /// One radius: the first round's margin is six standard deviations of
    /// the drawn volume, as before. The wide lognormal: the volumes spread
    /// about 5 times more, so the same `6 / sqrt(N)` is little more than one
    /// standard deviation, and an extra round draws the deficit plus six.
    #[test]
    fn margins_in_standard_deviations_of_the_drawn_volume() {
        let mono = crate::scene::for_tests(
            "box = [30.0, 30.0, 30.0]\nradius = 1.0\ntarget_fraction = 0.6\n",
        );
        assert_eq!(mono.sizes.volume_spread(), 1.0);
        let (_, fraction) = relax_draw(&mono, 0.6);
        let sds = (fraction - 0.6) / drawn_volume_sd(&mono, 0.6);
        assert!((sds - 6.0).abs() < 1e-6, "{sds}");

        let wide = wide(1);
        let spread = wide.sizes.volume_spread();
        assert!((4.0..6.0).contains(&spread), "spread {spread}");
        let (_, fraction) = relax_draw(&wide, 0.6);
        let sd = drawn_volume_sd(&wide, 0.6);
        let sds = (fraction - 0.6) / sd;
        assert!(sds < 1.5, "first-round margin {sds} standard deviations");
        // A round draws the deficit and six standard deviations more.
        let more = round_fraction(&wide, 0.6, 0.58);
        assert!((more - (0.02 + 6.0 * sd)).abs() < 1e-12, "{more}");
        assert_eq!(round_fraction(&wide, 0.6, 0.61), 6.0 * sd);
    }

    /// The draw of the scene holds the target's volume for seeds
    /// 1-20 (three of which the first round leaves short: 7, 13 and 20),
    /// and the seeds the first round serves are drawn exactly as before.
    #[test]
    fn relax_insert_holds_the_target_volume_for_seeds_1_to_20() {
        let mut short = Vec::new();
        for seed in 1..=20 {
            let scene = wide(seed);
            let (plan, fraction) = first_round(&scene);
            let params = InsertParams {
                seed,
                sizes: &scene.sizes,
                insertion_fraction: fraction,
            };
            let (p, rounds) = relax_insert(&scene, 0.6, &plan, &params, &Local, |_| {}).unwrap();
            let (_, phi) = measure::measure_fraction(&plan, &p, &Local, |_| true);
            assert!(phi >= 0.6, "seed {seed}: drawn {phi}");
            if rounds == 0 {
                assert_eq!(p, insert::insert(&plan, &params), "seed {seed}");
            } else {
                short.push(seed);
                let first = insert::insert(&plan, &params);
                let (_, first_phi) = measure::measure_fraction(&plan, &first, &Local, |_| true);
                assert!(first_phi < 0.6, "seed {seed}");
            }
            // Ids unique and in order within each cell (canonical order).
            for c in 0..plan.local_cells() {
                assert!(p.id[p.cell(c)].windows(2).all(|w| w[0] < w[1]));
            }
        }
        assert_eq!(short, [7, 13, 20]);
    }

    /// The 32-bit row index of a rank: refused just above the limit, with
    /// the number of ranks that fits; accepted at it.
    #[test]
    fn rows_per_rank_boundary() {
        assert!(check_rank_rows(MAX_ROWS_PER_RANK, 1).is_ok());
        assert!(check_rank_rows(2.0 * MAX_ROWS_PER_RANK, 2).is_ok());
        let e = check_rank_rows(MAX_ROWS_PER_RANK * 1.0001, 1).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let text = e.to_string();
        assert!(
            text.contains("number of ranks") && text.contains("at least 2 ranks"),
            "{text}"
        );
        let e = check_rank_rows(1.7e9 * 6.0, 2).unwrap_err();
        assert!(e.to_string().contains("at least 3 ranks"), "{e}");
    }
}
