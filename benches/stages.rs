//! Criterion benches of the pipeline stages on one process: insertion and
//! each deletion algorithm at 10^5 and 10^6 candidates (periodic box,
//! radius 1, insertion fraction 5).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use packgen::candidates::insert;
use packgen::comm::Local;
use packgen::delete::{greedy, min_overlaps, priority, Context};
use packgen::grid::CellGrid;
use packgen::insert::InsertParams;
use packgen::plan::Plan;
use packgen::psd::SizeDistribution;
use std::time::Duration;

const FRACTION: f64 = 5.0;

/// A periodic cube holding about `candidates` radius-1 candidates.
fn plan_for(candidates: f64) -> Plan {
    let side = (candidates * 4.0 / 3.0 * std::f64::consts::PI / FRACTION).cbrt();
    let grid = CellGrid::new([0.0; 3], [side; 3], [true; 3], 2.0);
    Plan::new(grid, 0, 1).unwrap()
}

fn stages(c: &mut Criterion) {
    let sizes = SizeDistribution::Mono(1.0);
    let params = InsertParams {
        seed: 1,
        sizes: &sizes,
        insertion_fraction: FRACTION,
    };
    let mut group = c.benchmark_group("stages");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    for candidates in [1e5, 1e6] {
        let plan = plan_for(candidates);
        let label = format!("{candidates:.0e}");
        group.bench_with_input(BenchmarkId::new("insert", &label), &plan, |b, plan| {
            b.iter(|| insert(plan, &params).unwrap())
        });
        let particles = insert(&plan, &params).unwrap();
        let ctx = Context::new(&plan, &particles, &Local, 0.0, 1, 0.0).unwrap();
        group.bench_function(BenchmarkId::new("algorithm_1", &label), |b| {
            b.iter(|| {
                let mut states = vec![0u8; particles.len()];
                greedy::run(&ctx, &mut states);
                states
            })
        });
        group.bench_function(BenchmarkId::new("algorithm_2", &label), |b| {
            b.iter(|| {
                let mut states = vec![0u8; particles.len()];
                min_overlaps::run(&ctx, &mut states, None, |_, _| Ok(())).unwrap();
                states
            })
        });
        group.bench_function(BenchmarkId::new("priority", &label), |b| {
            b.iter(|| {
                let mut states = vec![0u8; particles.len()];
                priority::run(&ctx, &mut states, |_, _, _, _| Ok(())).unwrap();
                states
            })
        });
    }
    group.finish();
}

criterion_group!(benches, stages);
criterion_main!(benches);
