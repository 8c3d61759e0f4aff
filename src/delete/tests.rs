//! The deletion algorithms' rounds against brute-force sequential runs.

use super::*;
use crate::comm::Local;
use crate::grid::CellGrid;

/// Runs algorithm 1 or 2 over hand-placed unit spheres, with a seed
/// whose priorities visit sphere `visit_first` first (ids are implicit
/// in the store, so the seed is searched for).
fn survivors(spheres: &[([f64; 3], f64)], algorithm: u8, visit_first: usize) -> Vec<usize> {
    let grid = CellGrid::new([0.0; 3], [12.0; 3], [false; 3], 2.0);
    let plan = Plan::new(grid, 0, 1).unwrap();
    let (store, row_of) = Candidates::from_spheres(&plan, spheres);
    let first = |seed: u64| {
        let ctx = Context::new(&plan, &store, &Local, 0.0, seed, 0.0).unwrap();
        let p = |k: usize| ctx.priority(ctx.id(row_of[k]));
        (0..spheres.len()).all(|k| k == visit_first || p(visit_first) < p(k))
    };
    let seed = (0..).find(|&s| first(s)).unwrap();
    let ctx = Context::new(&plan, &store, &Local, 0.0, seed, 0.0).unwrap();
    let mut states = vec![0u8; store.len()];
    match algorithm {
        1 => {
            greedy::run(&ctx, &mut states);
        }
        _ => min_overlaps::run(&ctx, &mut states, None, |_, _| Ok(())).unwrap(),
    }
    (0..spheres.len())
        .filter(|&k| states[row_of[k]] & state::DELETED == 0)
        .collect()
}

/// The seed's Example 1: a centre sphere overlapping four that do not
/// overlap each other. Visiting the centre first, algorithm 1 keeps only
/// it; algorithm 2 deletes the centre and keeps the four.
#[test]
fn seed_example_1_star() {
    let c = [6.0, 6.0, 6.0];
    let star = [
        (c, 1.0),
        ([c[0] + 1.5, c[1], c[2]], 1.0),
        ([c[0] - 1.5, c[1], c[2]], 1.0),
        ([c[0], c[1] + 1.5, c[2]], 1.0),
        ([c[0], c[1] - 1.5, c[2]], 1.0),
    ];
    assert_eq!(survivors(&star, 1, 0), vec![0]);
    assert_eq!(survivors(&star, 2, 0), vec![1, 2, 3, 4]);
}

/// The seed's Example 2: a chain of three where the ends do not touch.
/// Both algorithms keep the two ends (algorithm 2 removes the middle, the
/// most overlapped; algorithm 1 visiting an end first deletes the middle).
#[test]
fn seed_example_2_chain() {
    let chain = [
        ([3.0, 6.0, 6.0], 1.0),
        ([4.5, 6.0, 6.0], 1.0),
        ([6.0, 6.0, 6.0], 1.0),
    ];
    assert_eq!(survivors(&chain, 1, 0), vec![0, 2]);
    assert_eq!(survivors(&chain, 2, 0), vec![0, 2]);
    // Visiting the middle first, algorithm 1 keeps only the middle.
    assert_eq!(survivors(&chain, 1, 1), vec![1]);
}

/// Against a plain sequential implementation in priority order, on
/// random polydisperse candidates.
#[test]
fn rounds_equal_the_sequential_algorithms() {
    // A narrow distribution (the single grid) and a wide one (levels).
    sequential_check([10.0, 9.0, 8.0], "uniform:0.4,1", 2.0, false);
    sequential_check([5.0, 3.0, 3.0], "lognormal:0.05,0.6", 0.8, true);
    // A periodic axis of two cells, the fewest a scene allows (the
    // other cell at both offsets).
    sequential_check([4.0, 9.0, 6.0], "uniform:0.4,1", 2.0, false);
    // One radius (its own limit in the distance test).
    sequential_check([10.0, 9.0, 8.0], "mono", 2.0, false);
}

fn sequential_check(len: [f64; 3], psd: &str, insertion_fraction: f64, levels: bool) {
    let sizes = match psd {
        "mono" => crate::psd::SizeDistribution::Mono(0.7),
        _ => crate::psd::SizeDistribution::parse(psd, None).unwrap(),
    };
    let grid = CellGrid::new([0.0; 3], len, [true, false, true], 2.0 * sizes.r_max());
    let plan = Plan::new(grid.clone(), 0, 1).unwrap();
    let params = crate::insert::InsertParams {
        seed: 9,
        sizes: &sizes,
        insertion_fraction,
    };
    let store = crate::candidates::insert(&plan, &params).unwrap();
    // The brute force sees the f64 centres and ids that are written out.
    let p = store.survivors(&plan, |_| true).unwrap();
    let ctx = Context::new(&plan, &store, &Local, 0.0, 9, 0.0).unwrap();
    assert_eq!(ctx.level_search().is_some(), levels, "{psd}");
    let n = p.len();
    let conflicts: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| {
                    j != i
                        && grid.distance2(&p.position[i], &p.position[j]).sqrt() < p.r(i) + p.r(j)
                })
                .collect()
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| rng::priority(9, p.id[i]));
    // Algorithm 1, sequentially.
    let mut alive = vec![true; n];
    for &i in &order {
        if alive[i] {
            for &j in &conflicts[i] {
                alive[j] = false;
            }
        }
    }
    let mut states = vec![0u8; n];
    greedy::run(&ctx, &mut states);
    let kept = |states: &[u8]| {
        states
            .iter()
            .map(|s| s & state::DELETED == 0)
            .collect::<Vec<_>>()
    };
    assert_eq!(alive, kept(&states), "{psd} in {len:?}");
    // Algorithm 2, sequentially, from the largest count and from below
    // it (the first round then marks counts above its threshold).
    let count = |alive: &[bool], i: usize| conflicts[i].iter().filter(|&&j| alive[j]).count();
    let top = (0..n).map(|i| count(&vec![true; n], i)).max().unwrap();
    assert!(top > 4, "{psd}: {top}");
    for start in [None, Some(top as u32 / 2)] {
        let mut alive = vec![true; n];
        for m in (1..=start.map_or(top, |s| s as usize)).rev() {
            for &i in &order {
                if alive[i] && count(&alive, i) >= m {
                    alive[i] = false;
                }
            }
        }
        // The rounds' figures add up to what a pass over the deleted
        // candidates gives (their volume exactly, in fixed point).
        let run = || {
            let mut states = vec![0u8; n];
            let (mut deleted, mut volume, mut last_pairs) = (0, 0, u64::MAX);
            min_overlaps::run(&ctx, &mut states, start, |round, _| {
                deleted += round.deleted;
                volume += round.deleted_volume;
                last_pairs = round.overlapping_pairs;
                Ok(())
            })
            .unwrap();
            (states, deleted, volume, last_pairs)
        };
        // On one thread the rounds decide in priority order, depth first
        // (`resolve`, one radius); on more, in sweeps.
        let alone = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let (states_alone, ..) = alone.install(run);
        let (states, deleted, volume, last_pairs) = run();
        assert_eq!(
            alive,
            kept(&states_alone),
            "{psd}, start {start:?}, one thread"
        );
        assert_eq!(alive, kept(&states), "{psd}, start {start:?}");
        let gone: Vec<usize> = (0..n).filter(|&i| !alive[i]).collect();
        assert_eq!(deleted, gone.len() as u64, "{psd}");
        let box_volume = grid.volume();
        let expected: u128 = gone
            .iter()
            .map(|&i| crate::measure::volume_fixed(p.r(i), box_volume))
            .sum();
        assert_eq!(volume, expected, "{psd}");
        assert_eq!(last_pairs, 0, "{psd}");
        assert!(alive.iter().filter(|&&a| a).count() > 10);
    }
    // Priority, in brute-force rounds: every undecided sphere whose
    // (degree, priority) is below each undecided neighbour's is kept,
    // and its undecided neighbours go.
    let (mut undecided, mut alive) = (vec![true; n], vec![true; n]);
    while undecided.iter().any(|&u| u) {
        let degree: Vec<usize> = (0..n)
            .map(|i| conflicts[i].iter().filter(|&&j| undecided[j]).count())
            .collect();
        let key = |i: usize| (degree[i], rng::priority(9, p.id[i]));
        let chosen: Vec<usize> = (0..n)
            .filter(|&i| {
                undecided[i]
                    && conflicts[i]
                        .iter()
                        .all(|&j| !undecided[j] || key(j) > key(i))
            })
            .collect();
        for &i in &chosen {
            undecided[i] = false;
            for &j in &conflicts[i] {
                if undecided[j] {
                    (undecided[j], alive[j]) = (false, false);
                }
            }
        }
    }
    let mut states = vec![0u8; n];
    priority::run(&ctx, &mut states, |_, _, _, _| Ok(())).unwrap();
    assert_eq!(alive, kept(&states), "{psd}, priority");
}
