//! Criterion bench of one relaxation iteration: 10^5 radius-1 spheres in a
//! periodic cube at packing fraction 0.60, placed as `packgen` places them
//! (insertion a little above the target, random deletion down to it), on
//! one process with the default threads. Each sample starts from the same
//! placed state (the first, most overlapped iteration).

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
    let sizes = SizeDistribution::Mono(1.0);
    let side = (SPHERES * 4.0 / 3.0 * std::f64::consts::PI / TARGET).cbrt();
    let grid = CellGrid::new([0.0; 3], [side; 3], [true; 3], 2.0 * (1.0 + RELAX_SKIN));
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
    let mut group = c.benchmark_group("relax");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    group.bench_function(format!("iteration_{n}_spheres_0.60"), |b| {
        b.iter_batched(
            || start.clone(),
            |mut s| s.iteration(&plan, &Local),
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(benches, relax);
criterion_main!(benches);
