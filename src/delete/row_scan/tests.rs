//! The run scans against the gathered kernel, and the SIMD run scans
//! against the portable one.

use super::super::neighbourhood::Neighbourhood;
use super::*;
use crate::candidates::CandidateRadii;
use crate::grid::CellGrid;

/// Every row's conflicts from the store in place are the gathered
/// kernel's, in the same order: walls and periodic axes (two cells
/// across included), ranks with halo cells, runs shorter and longer
/// than a block, rows left out, overlaps tolerated.
#[test]
fn row_scans_find_the_gathered_conflicts() {
    let mut next = crate::rng::test_stream(0x9e37_79b9_7f4a_7c15u64);
    let mut uniform = move || crate::rng::unit(next());
    // Box, periodic axes, rank, ranks, spheres drawn.
    type Scene = ([f64; 3], [bool; 3], usize, usize, usize);
    let scenes: [Scene; 5] = [
        ([12.0, 10.0, 9.0], [false; 3], 0, 1, 600),
        ([12.0, 10.0, 9.0], [true; 3], 0, 1, 600),
        ([4.0, 14.0, 8.5], [true, false, true], 0, 1, 900),
        ([14.0, 8.0, 8.0], [true, true, false], 1, 3, 700),
        ([10.0, 6.0, 6.0], [false; 3], 0, 1, 100),
    ];
    for (len, periodic, rank, ranks, count) in scenes {
        let grid = CellGrid::new([0.0; 3], len, periodic, 2.0);
        let plan = Plan::new(grid, rank, ranks).unwrap();
        let g = &plan.grid;
        let spheres: Vec<([f64; 3], f64)> = (0..count)
            .map(|_| ([0, 1, 2].map(|a| uniform() * len[a]), 1.0))
            .filter(|s| plan.local_of_coords(g.coords_of(&s.0)).is_some())
            .collect();
        let (mut store, _) = Candidates::from_spheres(&plan, &spheres);
        store.radius = CandidateRadii::Uniform(1.0);
        let left_out: Vec<bool> = (0..store.len()).map(|_| uniform() < 0.3).collect();
        let include = |i: usize| !left_out[i];
        for threshold in [0.0, 0.1] {
            let reach = Reach {
                step: g.h.map(|h| h / UNIT),
                threshold,
            };
            let (mut nb, mut scan) = (Neighbourhood::default(), RowScan::default());
            let mut pairs = 0;
            for c in 0..plan.local_cells() {
                nb.gather(&plan, &store, c, include);
                for e in nb.centre() {
                    let (i, _) = nb.entry(e);
                    let gathered: Vec<(usize, u64)> =
                        nb.conflicts(e, &reach, &store.radius).iter().collect();
                    let scanned: Vec<(usize, u64)> = scan
                        .conflicts(&plan, &store, c, i, include, &reach, 1.0)
                        .iter()
                        .collect();
                    assert_eq!(scanned, gathered, "cell {c} row {i}");
                    pairs += gathered.len();
                }
            }
            assert!(pairs > 0);
        }
    }
}

/// The AVX2 run scan, and the AVX-512 one where the CPU has it, write
/// what the portable one does, on runs shorter and longer than a
/// block, straddling cell boundaries, with separations at the limit
/// itself.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[test]
fn simd_run_scans_equal_the_portable_ones() {
    let mut next = crate::rng::test_stream(0x2545_f491_4f6c_dd1du64);
    for len in 1..40 {
        for _ in 0..200 {
            let o: [Vec<u16>; 3] =
                std::array::from_fn(|_| (0..len).map(|_| next() as u16).collect());
            let first = (next() % 1000) as usize;
            let mut bounds = [
                first + (next() % 45) as usize,
                first + (next() % 45) as usize,
            ];
            bounds.sort();
            let frame = RunFrame {
                image: std::array::from_fn(|_| (next() % 196_608) as i32 - 131_072),
                rise: [65_536, [65_536, -131_072][next() as usize % 2]],
                bounds,
                slot: (next() % 70) as u32,
            };
            let step = [1.0 / 65_536.0, 0.75 / 65_536.0, 1.25 / 65_536.0];
            // A limit met exactly by the first row now and then.
            let lim2 = if next().is_multiple_of(4) {
                let q = [0, 1, 2].map(|axis| o[axis][0] as i32 + frame.image[axis]);
                separation2(q, step)
            } else {
                (next() % 4096) as f64 / 1024.0
            };
            let limit = Limit { step, lim2 };
            let o = [&o[0][..], &o[1][..], &o[2][..]];
            let mut a = (vec![0u32; len + BLOCK], vec![0u32; len + BLOCK]);
            let mut b = a.clone();
            let n = scan_run_portable::<1>(o, first, &frame, limit, (&mut a.0, &mut a.1));
            // SAFETY: the build enables AVX2.
            let m = unsafe { avx2::scan_run::<1>(o, first, &frame, limit, (&mut b.0, &mut b.1)) };
            assert_eq!(n, m);
            assert_eq!(a.0[..n], b.0[..n]);
            assert_eq!(a.1[..n], b.1[..n]);
            if avx512::available() {
                // The run as rows `first..` of a store.
                let whole = o.map(|o| [&vec![0; first][..], o].concat());
                let segment = Segment {
                    rows: first as u32..(first + len) as u32,
                    frame,
                };
                let mut c = (vec![0u32; len + SPARE], vec![0u32; len + SPARE]);
                let whole = [&whole[0][..], &whole[1], &whole[2]];
                // SAFETY: the CPU has AVX-512 (checked above).
                let k = unsafe {
                    avx512::scan_segments::<1>(whole, &[segment], limit, &mut c.0, &mut c.1)
                };
                assert_eq!(n, k);
                assert_eq!(a.0[..n], c.0[..n]);
                assert_eq!(a.1[..n], c.1[..n]);
            }
        }
    }
}
