//! Criterion bench of one relaxation iteration: 10^5 spheres in a periodic
//! cube at packing fraction 0.60, placed as `packgen` places them
//! (insertion a little above the target, random deletion down to it), on
//! one process with the default threads. Each sample starts from the same
//! placed state (the first, most overlapped iteration). Three size
//! distributions: one radius, a wide lognormal (radius ratio about 1:120)
//! and a bimodal 1:10 mixture (a third of the mass in fines); the wide ones
//! run on levels of cells, and their cost per sphere-iteration is compared
//! with one size's at the same count, with the candidate lists (the start
//! builds them, the iteration reuses them) and without (every pass finds
//! the candidates, as a pass that rebuilds the lists does).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use packgen::comm::Local;
use packgen::delete::{state, to_target};
use packgen::grid::CellGrid;
use packgen::insert::{insert, InsertParams};
use packgen::plan::Plan;
use packgen::psd::SizeDistribution;
use packgen::relax::bench::Relaxing;
use packgen::relax::RELAX_SKIN;
use std::time::Duration;

const SPHERES: f64 = 1e5;
const TARGET: f64 = 0.60;

fn relax(c: &mut Criterion) {
    let mut group = c.benchmark_group("relax");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    for (name, spec) in [
        ("mono", None),
        ("lognormal_0.05_0.6", Some("lognormal:0.05,0.6")),
        ("bimodal_1_10", Some("discrete:0.1@0.998,1.0@0.002")),
    ] {
        let sizes = spec.map_or(SizeDistribution::Mono(1.0), |s| {
            SizeDistribution::parse(s, None).unwrap()
        });
        let side = (SPHERES * sizes.mean_volume() / TARGET).cbrt();
        let edge = 2.0 * sizes.r_max() * (1.0 + RELAX_SKIN);
        let grid = CellGrid::new([0.0; 3], [side; 3], [true; 3], edge);
        let plan = Plan::new(grid, 0, 1).unwrap();
        let params = InsertParams {
            seed: 1,
            sizes: &sizes,
            insertion_fraction: TARGET * 1.02,
        };
        let mut particles = insert(&plan, &params);
        let mut states = vec![0u8; particles.len()];
        to_target::run(
            &plan,
            &particles,
            &Local,
            &mut states,
            1,
            packgen::measure::fixed_of(TARGET),
            to_target::Side::AtLeast,
        );
        let keep: Vec<bool> = states.iter().map(|s| s & state::DELETED == 0).collect();
        particles.retain(&keep);
        let n = particles.len();
        let start = Relaxing::new(&plan, &Local, particles, 1);
        // With the candidate lists (built with the start, reused by the
        // iteration) and without (the candidates found at every pass, as
        // in a pass that rebuilds the lists).
        for (lists, start) in [
            ("", start.clone()),
            ("_without_lists", start.without_lists()),
        ] {
            group.bench_function(format!("iteration_{name}_{n}_spheres_0.60{lists}"), |b| {
                b.iter_batched(
                    || start.clone(),
                    |mut s| s.iteration(&plan, &Local),
                    BatchSize::LargeInput,
                )
            });
        }
    }
    group.finish();
}

criterion_group!(benches, relax);
criterion_main!(benches);
