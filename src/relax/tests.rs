//! Relaxation on one process: the targets converge, walls contain, periodic
//! axes wrap, thread count does not matter, and awkward scenes stay stable.

use super::*;
use crate::comm::Local;
use crate::delete::{state, to_target};
use crate::grid::CellGrid;
use crate::insert::{insert, InsertParams};
use crate::measure;
use crate::psd::SizeDistribution;

/// A scene placed at the count `target` needs, as run.rs does: insertion a
/// little above the target, random deletion down to it.
pub(super) struct Setup {
    pub plan: Plan,
    pub particles: Particles,
}

pub(super) fn place(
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
    let plan = Plan::new(grid, 0, 1).unwrap();
    let params = InsertParams {
        seed,
        sizes: &sizes,
        insertion_fraction: target * 1.05,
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

fn params(max_iterations: u64) -> RelaxParams {
    RelaxParams {
        tolerance: DEFAULT_TOLERANCE,
        max_iterations,
        seed: 7,
    }
}

/// Relaxes and checks: converged, no overlap beyond the tolerance by the
/// independent measure, every centre in its cell, sorted by (cell, id),
/// inside the walls and wrapped on periodic axes.
fn relax_and_check(s: &mut Setup, max_iterations: u64) -> RelaxOutcome {
    let mut clock = StageClock::start("relax");
    let before = measure::measure(&s.plan, &s.particles, &Local, |_| true);
    let t = std::time::Instant::now();
    let out = relax(
        &s.plan,
        &Local,
        &mut s.particles,
        &params(max_iterations),
        &mut clock,
        |line| eprintln!("{line}"),
    );
    eprintln!(
        "{} particles, phi {:.4}: {out:?}, {:.2} s",
        before.particles,
        before.packing_fraction,
        t.elapsed().as_secs_f64()
    );
    assert!(out.converged, "{out:?}");
    check(s, &before, out.max_overlap);
    out
}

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
    let mut s = place([0.0; 3], [22.0; 3], [false; 3], "1", 0.60, 2);
    relax_and_check(&mut s, 100_000);
}

#[test]
fn polydisperse_uniform_periodic_065() {
    let mut s = place([0.0; 3], [22.0; 3], [true; 3], "uniform:0.5,1.5", 0.65, 3);
    relax_and_check(&mut s, 100_000);
}

#[test]
#[ignore]
fn bench_forces() {
    let l: f64 = std::env::var("BENCH_L")
        .map(|v| v.parse().unwrap())
        .unwrap_or(88.7);
    let mut s = place([0.0; 3], [l; 3], [true; 3], "1", 0.60, 1);
    let owned = s.particles.owned(&s.plan);
    let r = 1.0;
    let geo = Geometry::new(&s.plan, r, r);
    let mut work = Work {
        pos: Vec::new(),
        owned: owned.clone(),
        vel: vec![[0.0; 3]; owned.len()],
        force: Vec::new(),
        terms: Vec::new(),
        inv_mass: Vec::new(),
        anchor: Vec::new(),
        list: forces::NeighbourList::default(),
    };
    migrate::rebin(&s.plan, &Local, &mut s.particles, &mut work, &geo);
    let t = std::time::Instant::now();
    let mut st = forces::Overlaps::default();
    for _ in 0..20 {
        st = forces::forces(&s.plan, &s.particles, &mut work, &geo, 1);
    }
    eprintln!(
        "forces: {:.2} ms per call, {} entries",
        t.elapsed().as_secs_f64() / 20.0 * 1e3,
        work.list.entries()
    );
    if std::env::var("ONLY_FORCES").is_ok() {
        let t = std::time::Instant::now();
        for _ in 0..200 {
            st = forces::forces(&s.plan, &s.particles, &mut work, &geo, 1);
        }
        eprintln!(
            "forces: {:.2} ms per call",
            t.elapsed().as_secs_f64() / 200.0 * 1e3
        );
        return;
    }
    let t = std::time::Instant::now();
    for _ in 0..5 {
        migrate::rebin(&s.plan, &Local, &mut s.particles, &mut work, &geo);
    }
    eprintln!(
        "rebin: {:.2} ms per call",
        t.elapsed().as_secs_f64() / 5.0 * 1e3
    );
    let mut fire = fire::Fire::new(owned.len() as u64);
    let t = std::time::Instant::now();
    for _ in 0..20 {
        fire.step(&s.plan, &Local, &s.particles, &mut work, &geo, &st);
    }
    eprintln!(
        "step: {:.2} ms per call",
        t.elapsed().as_secs_f64() / 20.0 * 1e3
    );
}

#[test]
#[ignore]
fn bench_calibrate() {
    let g = CellGrid::new([0.0; 3], [88.7; 3], [true; 3], 2.4);
    let n = 100_000;
    let mut st = crate::rng::CellStream::new(1, 2, 3);
    let pos: Vec<[f64; 3]> = (0..n)
        .map(|_| [0, 1, 2].map(|_| 88.7 * st.uniform()))
        .collect();
    let idx: Vec<u32> = (0..10 * n)
        .map(|k| ((k / 10 + (k % 10) * 37) % n) as u32)
        .collect();
    let t = std::time::Instant::now();
    let mut acc = 0.0;
    for _ in 0..20 {
        for i in 0..n {
            for &j in &idx[10 * i..10 * i + 10] {
                let d2 = g.distance2(&pos[i], &pos[j as usize]);
                if d2 < 4.0 {
                    acc += d2.sqrt();
                }
            }
        }
    }
    eprintln!(
        "calibrate: {:.2} ns per pair ({acc})",
        t.elapsed().as_secs_f64() / 20.0 / (10 * n) as f64 * 1e9
    );
}

#[test]
#[ignore]
fn bench_kernel_variants() {
    let l: f64 = std::env::var("BENCH_L")
        .map(|v| v.parse().unwrap())
        .unwrap_or(88.7);
    let mut s = place([0.0; 3], [l; 3], [true; 3], "1", 0.60, 1);
    let owned = s.particles.owned(&s.plan);
    let geo = Geometry::new(&s.plan, 1.0, 1.0);
    let mut work = Work {
        pos: Vec::new(),
        owned: owned.clone(),
        vel: vec![[0.0; 3]; owned.len()],
        force: Vec::new(),
        terms: Vec::new(),
        inv_mass: Vec::new(),
        anchor: Vec::new(),
        list: forces::NeighbourList::default(),
    };
    migrate::rebin(&s.plan, &Local, &mut s.particles, &mut work, &geo);
    let (start, idx) = work.list.raw();
    let pos = &work.pos;
    let g = &s.plan.grid;
    let n = owned.len();
    let reps = 50;
    let time = |name: &str, f: &dyn Fn() -> f64| {
        let t = std::time::Instant::now();
        let mut x = 0.0;
        for _ in 0..reps {
            x += f();
        }
        eprintln!(
            "{name}: {:.2} ns per entry ({x:.3})",
            t.elapsed().as_secs_f64() / reps as f64 * 1e9 / idx.len() as f64
        );
    };
    time("delta only", &|| {
        let mut tot = 0.0;
        for k in 0..n {
            let pi = pos[k];
            for &j in &idx[start[k]..start[k + 1]] {
                let d = g.delta(&pos[j as usize], &pi);
                tot += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            }
        }
        tot
    });
    time("sqrt+div", &|| {
        let mut tot = 0.0;
        for k in 0..n {
            let pi = pos[k];
            let mut acc = [0.0; 3];
            for &j in &idx[start[k]..start[k + 1]] {
                let d = g.delta(&pos[j as usize], &pi);
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let dist = d2.sqrt();
                let s = if d2 < 4.004 { 2.002 / dist - 1.0 } else { 0.0 };
                acc[0] += s * d[0];
                acc[1] += s * d[1];
                acc[2] += s * d[2];
            }
            tot += acc[0] + acc[1] + acc[2];
        }
        tot
    });
    time("plain delta (no periodic)", &|| {
        let mut tot = 0.0;
        for k in 0..n {
            let pi = pos[k];
            let mut acc = [0.0; 3];
            for &j in &idx[start[k]..start[k + 1]] {
                let pj = pos[j as usize];
                let d = [pi[0] - pj[0], pi[1] - pj[1], pi[2] - pj[2]];
                let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let dist = d2.sqrt();
                let s = if d2 < 4.004 { 2.002 / dist - 1.0 } else { 0.0 };
                acc[0] += s * d[0];
                acc[1] += s * d[1];
                acc[2] += s * d[2];
            }
            tot += acc[0] + acc[1] + acc[2];
        }
        tot
    });
}

#[test]
#[ignore]
fn bench_kernel_local_delta() {
    let l: f64 = std::env::var("BENCH_L")
        .map(|v| v.parse().unwrap())
        .unwrap_or(88.7);
    let mut s = place([0.0; 3], [l; 3], [true; 3], "1", 0.60, 1);
    let owned = s.particles.owned(&s.plan);
    let geo = Geometry::new(&s.plan, 1.0, 1.0);
    let mut work = Work {
        pos: Vec::new(),
        owned: owned.clone(),
        vel: vec![[0.0; 3]; owned.len()],
        force: Vec::new(),
        terms: Vec::new(),
        inv_mass: Vec::new(),
        anchor: Vec::new(),
        list: forces::NeighbourList::default(),
    };
    migrate::rebin(&s.plan, &Local, &mut s.particles, &mut work, &geo);
    let (start, idx) = work.list.raw();
    let pos = &work.pos;
    let g = &s.plan.grid;
    let n = owned.len();
    let reps = 50;
    let per = g.periodic;
    let len = g.len;
    let half = [0.5 * len[0], 0.5 * len[1], 0.5 * len[2]];
    #[inline(always)]
    fn mi(d: f64, p: bool, l: f64, h: f64) -> f64 {
        if p {
            if d > h {
                d - l
            } else if d < -h {
                d + l
            } else {
                d
            }
        } else {
            d
        }
    }
    let t = std::time::Instant::now();
    let mut x = 0.0;
    for _ in 0..reps {
        let mut tot = 0.0;
        for k in 0..n {
            let pi = pos[k];
            for &j in &idx[start[k]..start[k + 1]] {
                let pj = pos[j as usize];
                let d = [
                    mi(pi[0] - pj[0], per[0], len[0], half[0]),
                    mi(pi[1] - pj[1], per[1], len[1], half[1]),
                    mi(pi[2] - pj[2], per[2], len[2], half[2]),
                ];
                tot += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            }
        }
        x += tot;
    }
    eprintln!(
        "local delta: {:.2} ns per entry ({x:.3})",
        t.elapsed().as_secs_f64() / reps as f64 * 1e9 / idx.len() as f64
    );
}
