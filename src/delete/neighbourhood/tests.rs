//! The gathered kernel's AVX2 and AVX-512 tests against the portable one, and the runs
//! of cells along a row.

use super::*;

/// The AVX2 test of one limit, and the AVX-512 one where this CPU has it,
/// find the portable test's entries, in the same order, and count as many
/// by the bits of their masks: gathered
/// lattice coordinates of three cells a side, padding, lengths around a
/// block, limits met exactly by a pair.
#[test]
fn avx2_gathered_tests_equal_the_portable_ones() {
    let mut next = crate::rng::test_stream(0x9e37_79b9_7f4a_7c15u64);
    let step = [1.0 / 65_536.0, 0.75 / 65_536.0, 1.25 / 65_536.0];
    let mut pairs = 0;
    // AVX2, and AVX-512 where this CPU has it.
    let kernels: Vec<bool> = [false, true]
        .into_iter()
        .filter(|&wide| !wide || Avx512::default().0)
        .collect();
    for len in 1usize..60 {
        let padded = len.div_ceil(BLOCK) * BLOCK;
        let mut nb = Neighbourhood::default();
        let mut coordinate = |k: usize| {
            if k < len {
                (next() % 196_608) as f64 - 65_536.0
            } else {
                FAR
            }
        };
        nb.x = (0..padded).map(&mut coordinate).collect();
        nb.y = (0..padded).map(&mut coordinate).collect();
        nb.z = (0..padded).map(&mut coordinate).collect();
        nb.len = len;
        for e in 0..len {
            let lim2 = if next().is_multiple_of(3) {
                // Exactly the squared distance of a pair: not a conflict.
                let j = next() as usize % len;
                let d = [
                    (nb.x[j] - nb.x[e]) * step[0],
                    (nb.y[j] - nb.y[e]) * step[1],
                    (nb.z[j] - nb.z[e]) * step[2],
                ];
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            } else {
                (next() % 4096) as f64 / 1024.0
            };
            let listed = |nb: &Neighbourhood, uniform: bool| {
                let mut hits = Vec::new();
                let hit = |j| {
                    hits.push(j);
                    false
                };
                if uniform {
                    nb.scan_uniform(e, step, lim2, Visit(hit));
                } else {
                    nb.scan(e, step, |_, _| lim2, Visit(hit));
                }
                hits
            };
            let portable = listed(&nb, false);
            for &wide in &kernels {
                nb.avx512 = Avx512(wide);
                assert_eq!(
                    portable,
                    listed(&nb, true),
                    "len {len}, entry {e}, AVX-512 {wide}"
                );
                let counted = nb.scan_uniform(e, step, lim2, Count);
                assert_eq!(
                    counted,
                    portable.len(),
                    "len {len}, entry {e}, AVX-512 {wide}"
                );
            }
            pairs += portable.len();
        }
    }
    assert!(pairs > 1000, "the limits must find conflicts: {pairs}");
}

/// The runs inside the grid (built without the sort) are the sorted
/// construction's, on walls and periodic axes, long and short.
#[test]
fn runs_inside_the_grid_are_the_sorted_ones() {
    use crate::grid::CellGrid;
    for (len, periodic) in [(20.0, false), (20.0, true), (4.0, true), (6.0, false)] {
        let grid = CellGrid::new([0.0; 3], [len; 3], [periodic; 3], 2.0);
        let plan = Plan::new(grid, 0, 1).unwrap();
        for axis in 0..3 {
            for c in 0..plan.grid.n[axis] {
                let (a, b) = (Runs::along(&plan, axis, c), Runs::sorted(&plan, axis, c));
                let view = |r: &Runs| -> Vec<(usize, usize, [i64; 3], Option<usize>)> {
                    r.iter()
                        .map(|r| (r.first, r.len, r.offset, r.centre))
                        .collect()
                };
                assert_eq!(
                    view(&a),
                    view(&b),
                    "axis {axis}, cell {c}, {len} {periodic}"
                );
            }
        }
    }
}
