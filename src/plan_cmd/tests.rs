//! Unit tests of `packgen plan`: its memory figure is the run's check
//! figure, recomputed here from the scene by hand, and it refuses exactly
//! where the run's check does.

use super::*;
use std::f64::consts::PI;

fn scene(toml: &str) -> Scene {
    crate::scene::for_tests(toml)
}

fn options(ranks: usize) -> PlanOptions {
    PlanOptions {
        ranks,
        threads: 2,
        memory_per_rank: None,
    }
}

/// A periodic box of radius-1 candidates at F = 5 on 3 ranks: candidates
/// F V / v, per rank a third; memory the run's bytes per candidate (the
/// compact store, state, rows, the larger of count and survivors) times
/// what the fullest rank holds (its 10 of the 30 planes and 2 halo planes),
/// plus the base every rank holds.
#[test]
fn deletion_memory_is_the_runs_check_figure() {
    let s = scene("box = [60.0, 40.0, 40.0]\nradius = 1.0\nperiodic = \"xyz\"\nalgorithm = 1\n");
    let sizing = size(&s, &options(3), None).unwrap();
    let candidates = 5.0 * 60.0 * 40.0 * 40.0 / (4.0 / 3.0 * PI);
    assert!(
        (sizing.total / candidates - 1.0).abs() < 1e-12,
        "{}",
        sizing.total
    );
    assert!((sizing.per_rank * 3.0 / candidates - 1.0).abs() < 1e-12);
    let per_candidate = crate::candidates::bytes_per_candidate(true) + 3.5;
    let expected = candidates * 12.0 / 30.0 * per_candidate + run::BASE_BYTES_PER_RANK;
    assert!(
        (sizing.memory.bytes_per_rank / expected - 1.0).abs() < 1e-12,
        "{} vs {expected}",
        sizing.memory.bytes_per_rank
    );
    // The run's own function, with the run's grid and parameters.
    let grid = CellGrid::new(s.origin, s.box_len, s.periodic, 2.0 * s.sizes.r_max());
    let params = InsertParams {
        seed: s.seed,
        sizes: &s.sizes,
        insertion_fraction: s.insertion_fraction,
    };
    let run_size = run::insert_size(
        &grid,
        &params,
        run::deletion_bytes_per_candidate(true, false, 5.0),
        3,
    )
    .unwrap();
    assert_eq!(sizing.memory, run_size.memory);
    assert_eq!(sizing.planes_per_rank, (10, 10));
    assert_eq!(sizing.usable_ranks, (1, 30));
    assert_eq!(sizing.neighbours, 2);
}

/// A size distribution adds its radius codes (2 bytes per candidate held,
/// the base aside).
#[test]
fn polydisperse_memory_adds_the_radius() {
    let mono = scene("box = [40.0, 40.0, 40.0]\nradius = 1.0\n");
    let poly = scene("box = [40.0, 40.0, 40.0]\npsd = \"uniform:0.5,1.0\"\n");
    let m = size(&mono, &options(2), None).unwrap();
    let p = size(&poly, &options(2), None).unwrap();
    let per = |s: &Sizing| {
        (s.memory.bytes_per_rank - run::BASE_BYTES_PER_RANK)
            / (s.total * run::held_share(&s.grid, 2))
    };
    assert!(
        (per(&p) - per(&m) - 2.0).abs() < 1e-9,
        "{} {}",
        per(&p),
        per(&m)
    );
}

/// A size distribution whose deletion searches on levels of cells adds
/// the level search's bytes per candidate; a narrow one does not (and the
/// run agrees on the levels).
#[test]
fn wide_deletion_memory_adds_the_level_search() {
    let narrow = scene("box = [40.0, 40.0, 40.0]\npsd = \"uniform:0.5,1.0\"\n");
    let wide = scene("box = [40.0, 40.0, 40.0]\npsd = \"lognormal:0.05,0.6\"\n");
    let per = |s: &Sizing| s.memory.per_item;
    let n = size(&narrow, &options(2), None).unwrap();
    let w = size(&wide, &options(2), None).unwrap();
    assert_eq!(per(&n), crate::candidates::bytes_per_candidate(false) + 3.5);
    assert_eq!(
        per(&w),
        per(&n) + crate::delete::levels::BYTES_PER_CANDIDATE
    );
}

/// Relaxation: the spheres the target needs, drawn with relaxation's margin,
/// at relaxation's bytes per sphere.
#[test]
fn relaxation_memory_is_the_runs_check_figure() {
    let s = scene(
        "box = [30.0, 30.0, 30.0]\nradius = 1.0\nperiodic = \"xyz\"\nalgorithm = \"relax\"\ntarget_fraction = 0.5\n",
    );
    let sizing = size(&s, &options(2), None).unwrap();
    let at_target = 0.5 * 27000.0 / (4.0 / 3.0 * PI);
    match sizing.work {
        Work::Relaxation {
            spheres,
            drawn,
            lists,
        } => {
            assert!(lists);
            assert!((spheres / at_target - 1.0).abs() < 1e-12);
            assert!(
                drawn > spheres && drawn < spheres * 1.2,
                "{drawn} {spheres}"
            );
        }
        ref w => panic!("not a relaxation: {w:?}"),
    }
    let (expected, fraction) = run::relax_draw(&s, 0.5);
    let relax = run::relax_need(&s, expected * fraction / 0.5, 2, true);
    assert!(sizing.memory.bytes_per_rank >= relax.bytes_per_rank);
    // Relaxation's grid (cells of 2.4) has 12 planes: 6 owned and 2 halo
    // planes on each of the 2 ranks.
    let per_sphere = crate::relax::bytes_per_sphere(true, false, true);
    let held = sizing.per_rank * 2.0 * 8.0 / 12.0;
    let want = held * per_sphere + run::BASE_BYTES_PER_RANK;
    assert!((sizing.memory.bytes_per_rank / want - 1.0).abs() < 1e-9);
}

/// A relaxation whose candidate lists do not fit is planned without them
/// (at their floor, for one radius, radii and levels of cells), and refused
/// only below that floor.
#[test]
fn relaxation_without_room_for_lists_goes_without_them() {
    for (sizes, mono, wide) in [
        ("radius = 1.0", true, false),
        ("psd = \"uniform:0.8,1.0\"", false, false),
        ("psd = \"lognormal:0.3,0.6\"", false, true),
    ] {
        let s = scene(&format!(
            "box = [30.0, 30.0, 30.0]\n{sizes}\nperiodic = \"xyz\"\nalgorithm = \"relax\"\ntarget_fraction = 0.5\n"
        ));
        let (expected, fraction) = run::relax_draw(&s, 0.5);
        let spheres = expected * fraction / 0.5;
        let with = run::relax_need(&s, spheres, 2, true).bytes_per_rank;
        let without = run::relax_need(&s, spheres, 2, false).bytes_per_rank;
        assert!(without < with, "{sizes}");
        // Between the two (the check allows 90 % of what is available).
        let between = (with + without) / 2.0 / 0.9;
        let sizing = size(&s, &options(2), Some(between)).unwrap();
        match sizing.work {
            Work::Relaxation { lists, .. } => assert!(!lists, "{sizes}"),
            ref w => panic!("not a relaxation: {w:?}"),
        }
        let floor = crate::relax::bytes_per_sphere(mono, wide, false);
        assert_eq!(sizing.memory.per_item, floor, "{sizes}");
        assert!(sizing.text().contains("candidate lists"), "{sizes}");
        let roomy = size(&s, &options(2), Some(with / 0.85)).unwrap();
        assert!(matches!(roomy.work, Work::Relaxation { lists: true, .. }));
        let err = size(&s, &options(2), Some(without / 0.95)).unwrap_err();
        assert!(err.to_string().contains("--target-fraction"), "{err}");
    }
}

/// The refusal is the run's: just above 90 % of the memory it refuses,
/// naming the fix, just below it accepts; more ranks fix it.
#[test]
fn refuses_where_the_run_refuses() {
    let s = scene("box = [40.0, 40.0, 40.0]\nradius = 1.0\nalgorithm = 1\n");
    let need = size(&s, &options(1), None).unwrap().memory;
    let limit = need.bytes_per_rank / 0.9;
    assert!(size(&s, &options(1), Some(limit * 1.001)).is_ok());
    let e = size(&s, &options(1), Some(limit * 0.999)).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    let run_error = run::check_memory_against(&need, limit * 0.999).unwrap_err();
    assert_eq!(e.to_string(), run_error.to_string());
    assert!(e.to_string().contains("use more ranks"), "{e}");
    assert!(size(&s, &options(2), Some(limit * 0.999)).is_ok());
}

/// More ranks than planes: the decomposition's refusal.
#[test]
fn refuses_more_ranks_than_planes() {
    let s = scene("box = [40.0, 40.0, 40.0]\nradius = 1.0\n");
    let e = size(&s, &options(21), None).unwrap_err();
    assert!(e.to_string().contains("use at most 20 ranks"), "{e}");
    assert!(size(&s, &options(20), None).is_ok());
}

/// The time estimate follows the documented constants.
#[test]
fn time_from_the_constants() {
    let s = scene("box = [40.0, 40.0, 40.0]\nradius = 1.0\nalgorithm = 2\n");
    let sizing = size(&s, &options(2), None).unwrap();
    let per_rank = sizing.per_rank;
    let want = per_rank * MIN_OVERLAPS_NS_PER_CANDIDATE * 1e-9 / 2.0;
    assert!((sizing.stage_seconds / want - 1.0).abs() < 1e-12);
    let text = sizing.text();
    assert!(text.contains("time delete"), "{text}");
}

/// A target without a named algorithm may end in relaxation: the plan says so.
#[test]
fn notes_the_switch_to_relaxation() {
    let s = scene("box = [40.0, 40.0, 40.0]\nradius = 1.0\ntarget_fraction = 0.25\n");
    let text = size(&s, &options(1), None).unwrap().text();
    assert!(text.contains("--algorithm relax"), "{text}");
    let named =
        scene("box = [40.0, 40.0, 40.0]\nradius = 1.0\ntarget_fraction = 0.25\nalgorithm = 1\n");
    let text = size(&named, &options(1), None).unwrap().text();
    assert!(!text.contains("--algorithm relax"), "{text}");
}

/// A wide distribution whose level search does not fit the memory is
/// planned on the single grid (the same conflicts, no index), and refused
/// only when that does not fit either.
#[test]
fn a_level_search_that_does_not_fit_falls_back_to_the_single_grid() {
    let wide = scene("box = [6.0, 6.0, 6.0]\npsd = \"lognormal:0.05,0.6\"\nalgorithm = \"1\"\n");
    let levels = run::deletion_bytes_per_candidate_of(&wide);
    let single = run::deletion_bytes_per_candidate(false, false, wide.insertion_fraction);
    assert_eq!(levels, single + crate::delete::levels::BYTES_PER_CANDIDATE);
    let roomy = size(&wide, &options(1), None).unwrap();
    let per = |s: &Sizing| s.memory.per_item;
    assert_eq!(per(&roomy), levels);
    // Memory for the single grid but not for the index.
    let need = |bytes: f64| roomy.memory.held * bytes + run::BASE_BYTES_PER_RANK;
    let between = (need(single) + need(levels)) / 2.0 / 0.9;
    let tight = size(&wide, &options(1), Some(between)).unwrap();
    assert_eq!(per(&tight), single);
    assert!(size(&wide, &options(1), Some(0.5 * need(single))).is_err());
}
