//! Relaxation on one process: the targets converge, walls contain, periodic
//! axes wrap, the thread count does not matter, and awkward scenes stay
//! stable. (Rank-count independence needs mpirun: tests/integration.)

use super::*;
use crate::comm::Local;
use crate::delete::{state, to_target};
use crate::error::try_resize;
use crate::grid::CellGrid;
use crate::insert::{insert, InsertParams};
use crate::measure;
use crate::psd::SizeDistribution;

/// A scene placed at the count `target` needs, as run.rs does: insertion a
/// little above the target, random deletion down to it.
struct Setup {
    plan: Plan,
    particles: Particles,
}

fn place(
    origin: [f64; 3],
    box_len: [f64; 3],
    periodic: [bool; 3],
    sizes: &str,
    target: f64,
    seed: u64,
) -> Setup {
    let sizes = match sizes.parse::<f64>() {
        Ok(r) => SizeDistribution::Mono(r),
        Err(_) => SizeDistribution::parse(sizes, None).unwrap(),
    };
    let grid = CellGrid::new(
        origin,
        box_len,
        periodic,
        2.0 * sizes.r_max() * (1.0 + RELAX_SKIN),
    );
    place_on(grid, &sizes, target, seed)
}

/// [`place`] on the cells of `grid` (its axes in any order).
fn place_on(grid: CellGrid, sizes: &SizeDistribution, target: f64, seed: u64) -> Setup {
    let plan = Plan::new(grid, 0, 1).unwrap();
    let params = InsertParams {
        seed,
        sizes,
        insertion_fraction: target * 1.1,
    };
    let mut particles = insert(&plan, &params);
    let mut states = vec![0u8; particles.len()];
    to_target::run(
        &plan,
        &particles,
        &Local,
        &mut states,
        seed,
        measure::fixed_of(target),
        to_target::Side::AtLeast,
    );
    let keep: Vec<bool> = states.iter().map(|s| s & state::DELETED == 0).collect();
    particles.retain(&keep);
    Setup { plan, particles }
}

fn run(s: &mut Setup, max_iterations: u64) -> RelaxOutcome {
    let mut clock = StageClock::start("relax");
    let params = RelaxParams {
        tolerance: DEFAULT_TOLERANCE,
        max_iterations,
        seed: 7,
        ..RelaxParams::default()
    };
    let t = std::time::Instant::now();
    let out = relax(
        &s.plan,
        &Local,
        &mut s.particles,
        &params,
        &mut clock,
        |_| {},
    )
    .unwrap();
    eprintln!(
        "{} particles: {out:?}, {:.2} s",
        s.particles.len(),
        t.elapsed().as_secs_f64()
    );
    let mut trace = crate::trace::RunTrace::default();
    clock.finish(&mut trace);
    let rows = &trace.stages[0].rows;
    assert!(!rows.is_empty());
    assert_eq!(rows.last().unwrap().max_overlap, Some(out.max_overlap));
    out
}

/// Relaxes, and checks convergence and the store (see [`check`]).
fn relax_and_check(s: &mut Setup, max_iterations: u64) -> RelaxOutcome {
    let before = measure::measure(&s.plan, &s.particles, &Local, |_| true);
    let out = run(s, max_iterations);
    assert!(out.converged && !out.stalled, "{out:?}");
    check(s, &before, out.max_overlap);
    out
}

/// No overlap beyond the tolerance by the independent measure, the same
/// spheres, every centre in its cell, cells sorted by id, inside the walls
/// and wrapped on periodic axes.
fn check(s: &Setup, before: &measure::Stats, max_overlap: f64) {
    let (plan, p) = (&s.plan, &s.particles);
    let after = measure::measure(plan, p, &Local, |_| true);
    assert_eq!(after.particles, before.particles);
    assert_eq!(after.packing_fraction, before.packing_fraction);
    assert!(after.max_overlap < DEFAULT_TOLERANCE, "{after:?}");
    assert_eq!(after.max_overlap, max_overlap);
    let g = &plan.grid;
    for c in 0..plan.local_cells() {
        let ids = &p.id[p.cell(c)];
        assert!(ids.windows(2).all(|w| w[0] < w[1]), "cell {c} not sorted");
        for i in p.cell(c) {
            assert_eq!(g.coords_of(&p.position[i]), plan.coords_of_local(c));
            for a in 0..3 {
                let (x, r) = (p.position[i][a], p.r(i));
                let hi = g.lo[a] + g.len[a];
                if g.periodic[a] {
                    assert!(x >= g.lo[a] && x < hi, "axis {a}: {x} outside [lo, hi)");
                } else {
                    assert!(
                        x - r >= g.lo[a] && x + r <= hi,
                        "axis {a}: {x} crosses a wall"
                    );
                }
            }
        }
    }
}

#[test]
fn monodisperse_periodic_063() {
    let mut s = place([0.0; 3], [22.0; 3], [true; 3], "1", 0.63, 1);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn monodisperse_walls_060() {
    let mut s = place([0.0; 3], [34.0; 3], [false; 3], "1", 0.60, 2);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn polydisperse_uniform_periodic_065() {
    let mut s = place([0.0; 3], [22.0; 3], [true; 3], "uniform:0.5,1.5", 0.65, 3);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn thread_count_does_not_change_a_bit() {
    let relaxed = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut s = place(
                [-3.0, 1.0, 2.0],
                [30.0, 14.0, 12.0],
                [true, false, true],
                "uniform:0.4,1.0",
                0.62,
                4,
            );
            let out = run(&mut s, 100_000);
            assert!(out.converged);
            (out, s.particles)
        })
    };
    let (a, pa) = relaxed(1);
    let (b, pb) = relaxed(2);
    assert_eq!(a, b);
    assert_eq!(pa.id, pb.id);
    let bits = |p: &Particles| -> Vec<[u64; 3]> {
        p.position.iter().map(|x| x.map(f64::to_bits)).collect()
    };
    assert_eq!(bits(&pa), bits(&pb));
}

#[test]
fn far_from_the_origin() {
    let mut s = place(
        [1e6, -1e6, 1e6],
        [24.0; 3],
        [true, true, false],
        "1",
        0.6,
        5,
    );
    relax_and_check(&mut s, 100_000);
}

#[test]
fn size_ratio_one_to_ten() {
    let mut s = place([0.0; 3], [16.0; 3], [true; 3], "uniform:0.1,1.0", 0.62, 6);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn a_few_spheres_half_the_box_wide() {
    // Diameter 5.2 in a box of 12: one cell (or two) per axis.
    let mut s = place(
        [0.0; 3],
        [12.0; 3],
        [true; 3],
        "discrete:0.5@0.998,2.6@0.002",
        0.6,
        7,
    );
    let big = (0..s.particles.len())
        .filter(|&i| s.particles.r(i) > 2.0)
        .count();
    assert!(big >= 1, "the scene should hold a large sphere");
    relax_and_check(&mut s, 100_000);
}

#[test]
fn thin_boxes_a_few_diameters_high() {
    // Three diameters high between walls, periodic across; then walls all
    // round, two and a half diameters high.
    let mut s = place(
        [0.0; 3],
        [40.0, 40.0, 6.0],
        [true, true, false],
        "1",
        0.55,
        8,
    );
    relax_and_check(&mut s, 100_000);
    let mut s = place([0.0; 3], [30.0, 30.0, 5.0], [false; 3], "1", 0.45, 9);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn tiny_spheres_in_a_long_box() {
    // Radii 1e-4 of the box's long side (the narrow sides as narrow as a
    // periodic box may be, to keep the count down).
    let mut s = place([0.5; 3], [1.0, 4.4e-4, 4.4e-4], [true; 3], "1e-4", 0.5, 10);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn coincident_centres_are_pushed_apart() {
    let grid = CellGrid::new([0.0; 3], [8.0; 3], [true; 3], 2.0 * (1.0 + RELAX_SKIN));
    let plan = Plan::new(grid, 0, 1).unwrap();
    let spheres = [
        ([4.0, 4.0, 4.0], 1.0, 1),
        ([4.0, 4.0, 4.0], 1.0, 2),
        ([4.0, 4.0, 4.0], 1.0, 3),
    ];
    let mut s = Setup {
        particles: Particles::from_spheres(&plan, &spheres),
        plan,
    };
    let before = measure::measure(&s.plan, &s.particles, &Local, |_| true);
    let out = run(&mut s, 10_000);
    assert!(out.converged);
    check(&s, &before, out.max_overlap);
}

#[test]
fn a_jammed_target_stops_without_blowing_up() {
    // Far above random close packing: FIRE finds a jammed state and makes no
    // more progress; relaxation must say so, with the overlaps bounded.
    let mut s = place([0.0; 3], [12.0; 3], [true; 3], "1", 0.70, 11);
    let out = run(&mut s, 60_000);
    assert!(!out.converged && out.stalled, "{out:?}");
    assert!(out.iterations < 60_000);
    assert!(out.max_overlap < 0.2, "{out:?}");
    let after = measure::measure(&s.plan, &s.particles, &Local, |_| true);
    assert_eq!(after.max_overlap, out.max_overlap);
}

#[test]
fn minimum_image_matches_the_grid_bit_for_bit() {
    let g = CellGrid::new([-1.0, 0.0, 3.0], [10.0, 7.0, 5.0], [true, true, false], 1.0);
    let image = forces::MinImage::new(&g);
    let mut st = crate::rng::CellStream::new(1, 2, 3);
    let mut pts: Vec<[f64; 3]> = (0..200)
        .map(|_| [0, 1, 2].map(|a| g.lo[a] + g.len[a] * st.uniform()))
        .collect();
    // Separations of exactly half a box and just around it.
    pts.push([-1.0, 0.0, 3.0]);
    pts.push([4.0, 3.5, 5.5]);
    pts.push([4.0f64.next_up(), 3.5f64.next_down(), 5.5]);
    for a in &pts {
        for b in &pts {
            let (x, y) = (image.delta(a, b), g.delta(a, b));
            assert_eq!(x.map(f64::to_bits), y.map(f64::to_bits), "{a:?} {b:?}");
        }
    }
}

#[test]
fn wrap_lands_in_the_half_open_box() {
    let (lo, len) = (1e6f64, 24.0f64);
    let hi = lo + len;
    for x in [
        lo,
        hi,
        lo - 1e-12,
        hi - 1e-12,
        lo - 0.3,
        hi + 0.3,
        lo - len * 1.5,
        hi + len * 2.5,
        lo.next_down(),
        hi.next_down(),
    ] {
        let y = fire::wrap(x, lo, len, hi);
        assert!((lo..hi).contains(&y), "{x} -> {y}");
    }
}

#[test]
fn an_allocation_that_fails_is_a_typed_one_line_error() {
    // More than any address space: `try_reserve` fails, nothing aborts.
    let mut centres: Vec<[f64; 3]> = Vec::new();
    let err = try_resize(
        &mut centres,
        usize::MAX / 64,
        [0.0; 3],
        "relaxation (centres)",
    )
    .unwrap_err();
    assert!(matches!(err, crate::Error::OutOfMemory { .. }), "{err}");
    assert_eq!(err.exit_code(), 1);
    let text = err.to_string();
    assert_eq!(text.lines().count(), 1, "{text}");
    assert!(text.contains("relaxation (centres)"), "{text}");
    let err = try_filled(usize::MAX / 16, [0.0f32; 3], "forces").unwrap_err();
    assert!(err.to_string().contains("forces"), "{err}");
    // On one process `together` passes results through.
    let ids = |n: usize| try_resize(&mut Vec::<u64>::new(), n, 0, "relaxation (ids)");
    assert!(together(&Local, ids(4)).is_ok());
    assert!(together(&Local, ids(usize::MAX / 8)).is_err());
}

#[test]
fn bytes_per_sphere_covers_the_peak_columns() {
    // An iteration's peak: store (centre, id), velocity and force (f32),
    // single-precision centres, candidate lists at their budget (11
    // entries of 4 bytes and a 2-byte count), slack; a radius column (and
    // its single-precision copy) when they vary. A re-binning's is the
    // same: its order and new columns live in the lists' buffer.
    assert_eq!(bytes_per_sphere(true, false, true), 126.0);
    assert_eq!(bytes_per_sphere(false, false, true), 138.0);
    // On levels of cells: the store, velocity and force, the index (order,
    // key, cell starts at 4 cells per sphere), its single-precision
    // columns (centre and radius) and the lists (20 entries of 4 bytes and
    // a 4-byte count), slack: no level-ordered copy of the store.
    assert_eq!(bytes_per_sphere(false, true, true), 200.0);
    assert_eq!(bytes_per_sphere(true, true, true), 126.0);
    // Without the lists: a re-binning's scratch (its order and one new
    // column, 28 bytes) is the peak on the single grid; on levels the
    // index, its columns and the list lengths (a pass finds the
    // candidates again and keeps none).
    assert_eq!(bytes_per_sphere(true, false, false), 96.0);
    assert_eq!(bytes_per_sphere(false, false, false), 104.0);
    assert_eq!(bytes_per_sphere(false, true, false), 120.0);
    assert_eq!(bytes_per_sphere(true, true, false), 96.0);
    assert!(may_use_levels(0.01, 1.0) && !may_use_levels(0.6, 1.0));
    assert!(std::mem::size_of::<[f32; 3]>() == 12 && std::mem::size_of::<[f64; 3]>() == 24);
}

/// The candidate lists (reused between force passes while no particle
/// moved far) give the same bits as the prefilter at every pass, one size
/// periodic and a size distribution between walls, through re-bins.
#[test]
fn candidate_lists_change_no_bit() {
    for (sizes, periodic, target) in [
        ("1.0", [true; 3], 0.60),
        ("uniform:0.5,1.0", [false; 3], 0.55),
    ] {
        let s = place([0.0; 3], [14.0; 3], periodic, sizes, target, 3);
        let start = bench::Relaxing::new(&s.plan, &Local, s.particles.clone(), 1);
        let (mut a, mut b) = (start.clone(), start.without_lists());
        for it in 0..120 {
            a.iteration(&s.plan, &Local);
            b.iteration(&s.plan, &Local);
            let bits = |r: &bench::Relaxing| -> Vec<[u64; 3]> {
                r.positions().iter().map(|p| p.map(f64::to_bits)).collect()
            };
            assert!(bits(&a) == bits(&b), "{sizes}: iteration {it} differs");
        }
        assert!(
            a.passes_with_lists() > 20,
            "{sizes}: {} passes with lists",
            a.passes_with_lists()
        );
        assert_eq!(b.passes_with_lists(), 0);
        // The single grid's lists keep their buffer through a re-bin (its
        // scratch); without lists nothing keeps the scratch.
        a.rebin(&s.plan, &Local);
        b.rebin(&s.plan, &Local);
        assert!(
            a.list_buffer_words() > 0,
            "{sizes}: the lists' buffer is gone"
        );
        assert_eq!(
            b.list_buffer_words(),
            0,
            "{sizes}: scratch kept without lists"
        );
    }
}

/// A wide lognormal scene (radius ratio about 1:120, most of the volume in
/// a few large spheres) in a periodic box: its force kernel runs on levels
/// of cells.
fn wide_scene() -> Setup {
    place([0.0; 3], [3.0; 3], [true; 3], "lognormal:0.05,0.6", 0.6, 2)
}

#[test]
fn levels_find_the_pairs_the_single_grid_finds() {
    let s = wide_scene();
    let a = bench::Relaxing::new(&s.plan, &Local, s.particles.clone(), 1);
    assert!(
        a.levels() > 1,
        "the wide scene runs on {} level",
        a.levels()
    );
    let b = a.clone().without_levels(&s.plan);
    assert_eq!(b.levels(), 1);
    let ((wa, ea), (wb, eb)) = (a.overlaps(), b.overlaps());
    assert!(
        ea > 1000,
        "{ea} overlapping pair ends: too few to mean anything"
    );
    assert_eq!(ea, eb, "overlapping pair ends, levels vs single grid");
    assert!(
        (wa - wb).abs() <= 1e-12 * wb,
        "largest overlap {wa} vs {wb}"
    );
    // The same forces up to the order of their sums: one step apart by
    // rounding only.
    let (mut a, mut b) = (a, b);
    a.iteration(&s.plan, &Local);
    b.iteration(&s.plan, &Local);
    let worst = a
        .positions()
        .iter()
        .zip(b.positions())
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "positions after one step differ by {worst}");
}

#[test]
fn wide_candidate_lists_change_no_bit() {
    let s = wide_scene();
    let start = bench::Relaxing::new(&s.plan, &Local, s.particles.clone(), 1);
    assert!(start.levels() > 1);
    // Built by the first force pass.
    let built = start.list_builds();
    // On levels the re-bin's scratch is freed after it, not kept in the
    // single grid's unused list buffer (28 bytes per sphere beside the
    // levels' own lists: 180 against 153 MB on a box of 937 666 spheres).
    assert_eq!(start.list_buffer_words(), 0);
    let (mut a, mut b) = (start.clone(), start.without_lists());
    for it in 0..120 {
        a.iteration(&s.plan, &Local);
        b.iteration(&s.plan, &Local);
        let bits = |r: &bench::Relaxing| -> Vec<[u64; 3]> {
            r.positions().iter().map(|p| p.map(f64::to_bits)).collect()
        };
        assert!(bits(&a) == bits(&b), "iteration {it} differs");
    }
    assert!(
        a.passes_with_lists() > 40,
        "{} passes with lists",
        a.passes_with_lists()
    );
    assert_eq!(b.passes_with_lists(), 0);
    // The builds are counted for the progress lines (a pass in about five
    // builds them here), and none without lists.
    let builds = a.list_builds() - built;
    assert!(builds > 5 && builds < 120 - 40, "{builds} list builds");
    assert_eq!(b.list_builds(), built);
}

/// Rows of about 600 spheres (25 rows along x; those of radius 0.001 of
/// the box hold about 820) relaxed toward 0.62: late in the descent the
/// lists hold more than the old budget of 9.5 entries per sphere on
/// average, and no row may overflow the budget then (a row that does runs
/// the exact test instead of its lists). The start, near an ideal gas,
/// may.
#[test]
fn long_rows_fit_their_list_budget() {
    let grid = CellGrid::new(
        [0.0; 3],
        [700.0, 12.0, 12.0],
        [true; 3],
        2.0 * (1.0 + RELAX_SKIN),
    );
    // Slab axis y, rows along x (the slab axis would be the long one).
    let grid = CellGrid {
        order: [1, 2, 0],
        ..grid
    };
    let s = place_on(grid, &SizeDistribution::Mono(1.0), 0.62, 4);
    let mut r = bench::Relaxing::new(&s.plan, &Local, s.particles.clone(), 1);
    let mut early = 0;
    for it in 0..300 {
        r.iteration(&s.plan, &Local);
        if it == 50 {
            early = r.rows_over_budget();
        }
    }
    let mean = r.mean_list_length();
    assert!(mean > 9.5 && mean < 11.0, "{mean} entries per sphere");
    assert!(r.list_builds() > 30, "{} list builds", r.list_builds());
    assert_eq!(r.rows_over_budget(), early, "rows over budget late");
}

/// The force pass sums the FIRE terms row of cells by row of cells (the
/// bits of adding each row's terms in store order), on the single grid
/// only, and the integrator's fixed-point totals of those row sums agree
/// with its totals of every particle's terms and with plain float sums
/// (to 1e-9 of the sum of the magnitudes: each is an exact sum of terms
/// rounded to about 2^-40 of the largest).
#[test]
fn the_force_pass_sums_the_fire_terms_row_by_row() {
    let wide_psd = "lognormal:0.05,0.6";
    for (sizes, len) in [
        ("1", [12.0, 10.0, 11.0]),
        ("uniform:0.5,1", [12.0, 10.0, 11.0]),
        (wide_psd, [6.0, 5.0, 5.5]),
    ] {
        let mut s = place([0.0; 3], len, [true, false, true], sizes, 0.6, 3);
        let plan = &s.plan;
        let owned = s.particles.owned(plan);
        let (lo, hi) = radius_range(plan, &Local, &s.particles);
        let geo = Geometry::new(plan, lo, hi, 1.0, 1);
        // Velocities of both signs and several sizes, so that the power
        // has terms of both signs.
        let vel: Vec<[f32; 3]> = (0..owned.len())
            .map(|k| {
                let x = k as f32;
                [(0.37 * x).sin(), (0.11 * x).cos(), (0.05 * x).sin() * 3.0].map(|v| 0.01 * v)
            })
            .collect();
        let mut work = Work::new(owned.clone(), vel);
        work.levels = choose_levels(plan, &Local, &s.particles, hi);
        let wide = work.levels.is_some();
        assert_eq!(wide, sizes == wide_psd, "{sizes}");
        migrate::rebin(plan, &Local, &mut s.particles, &mut work).unwrap();
        let local = forces::forces(plan, &s.particles, &mut work, &geo, 7).unwrap();
        assert_eq!(work.rows_summed, !wide, "{sizes}");
        let inv = fire::InverseMass::new(&s.particles, lo);
        let o = owned.start;
        let term = |i: usize| forces::terms(&work.force[i - o], &work.vel[i - o], inv.of(i));
        if !wide {
            let rows = forces::rows(plan, &s.particles);
            assert_eq!(rows.len(), work.row_sums.len());
            for ((_, members), got) in rows.iter().zip(&work.row_sums) {
                let mut want = [0.0f64; 3];
                for i in members.clone() {
                    for (w, t) in want.iter_mut().zip(term(i)) {
                        *w += t;
                    }
                }
                assert_eq!(want.map(f64::to_bits), got.map(f64::to_bits), "{sizes}");
            }
        }
        let mut plain = [0.0f64; 3];
        let mut magnitude = [0.0f64; 3];
        for i in owned.clone() {
            for (k, t) in term(i).into_iter().enumerate() {
                plain[k] += t;
                magnitude[k] += t.abs();
            }
        }
        let f = fire::Fire::new(owned.len() as u64, lo, 0.1);
        let by_particle = {
            let rows_summed = std::mem::replace(&mut work.rows_summed, false);
            let sums = f.sums(&Local, &s.particles, &work, &local);
            work.rows_summed = rows_summed;
            sums
        };
        let used = f.sums(&Local, &s.particles, &work, &local);
        for (sums, what) in [(by_particle, "particles"), (used, "the pass's")] {
            let got = [sums.power, sums.force2, sums.vel2];
            for k in 0..3 {
                let err = (got[k] - plain[k]).abs();
                assert!(
                    err <= 1e-9 * magnitude[k],
                    "{sizes}, {what} sums, term {k}: {got:?} against {plain:?}"
                );
            }
        }
        assert!(
            plain[0] != 0.0 && magnitude[0] > plain[0].abs(),
            "{plain:?}"
        );
    }
}

/// The growth schedule's shake: at most `SHAKE` of the grown radius along
/// each axis, spread over that range, a pure function of (seed, step, id),
/// and nothing at factor 1 (the final descent, every quench) or with a wall.
#[test]
fn the_shake_is_bounded_and_a_function_of_seed_step_and_id() {
    let r = 0.7;
    let a = growth::shake(1.01, true);
    assert_eq!(a, growth::SHAKE);
    assert_eq!(growth::shake(1.0, true), 0.0);
    assert_eq!(growth::shake(1.01, false), 0.0);
    let shake = fire::Shake::new(a, 3, 40);
    let reach = growth::SHAKE * r;
    let all: Vec<[f64; 3]> = (0..20_000u64).map(|id| shake.of(id, r)).collect();
    for e in &all {
        assert!(e.iter().all(|x| x.abs() <= reach), "{e:?}");
    }
    let axis = |a: usize| all.iter().map(move |e| e[a]);
    for a in 0..3 {
        let mean = axis(a).sum::<f64>() / all.len() as f64;
        let top = axis(a).fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(mean.abs() < 0.02 * reach, "axis {a}: mean {mean}");
        assert!(top > 0.99 * reach, "axis {a}: largest {top}");
    }
    assert_eq!(shake.of(17, r), fire::Shake::new(a, 3, 40).of(17, r));
    assert_ne!(shake.of(17, r), shake.of(18, r));
    assert_ne!(shake.of(17, r), fire::Shake::new(a, 3, 41).of(17, r));
    assert_ne!(shake.of(17, r), fire::Shake::new(a, 4, 40).of(17, r));
    assert_eq!(fire::Shake::new(0.0, 3, 40).of(17, r), [0.0; 3]);
}
