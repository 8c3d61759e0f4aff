use super::*;

/// The single-precision prefilter keeps every candidate the exact test
/// keeps, in the same order, and perhaps a few just beyond the contact (so
/// the forces are the same bits with or without it), for folded and plain
/// separations, one and many radii, candidates right at the contact
/// distance, and the widest slack a long box gets; in the store's order and
/// through another (the levels' kernel: columns built through an order,
/// the exact test reading the store through it).
#[test]
fn prefilter_keeps_what_the_exact_test_keeps() {
    #[cfg(target_arch = "x86_64")]
    {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        let grid = crate::grid::CellGrid::new([0.0; 3], [10.0, 8.0, 6.0], [true, true, false], 2.4);
        let law = PairLaw {
            inflate: 1.001,
            scale: 1.0,
            r_min: 0.5,
            r_max: 1.0,
            image: MinImage::new(&grid),
            origin: grid.lo,
            slack: Some(SLACK),
            avx2: true,
            gravity: None,
        };
        let mut st = crate::rng::CellStream::new(3, 4, 5);
        let n = 203;
        let mut pos: Vec<[f64; 3]> = (0..n)
            .map(|_| [10.0 * st.uniform(), 8.0 * st.uniform(), 6.0 * st.uniform()])
            .collect();
        let r: Vec<f64> = (0..n).map(|_| 0.5 + st.uniform()).collect();
        let pi = pos[7];
        // Exactly at the contact distance (mono), and just inside.
        pos[11] = [pi[0] + 2.0 * 1.001, pi[1], pi[2]];
        pos[12] = [pi[0] + (2.0 * 1.001f64).next_down(), pi[1], pi[2]];
        let exact = Exact { pos: &pos, r: &r };
        let mut a = vec![0u32; n + 8];
        let mut c = vec![0u32; n + 8];
        let identity: Vec<u32> = (0..n as u32).collect();
        // A fixed shuffle (a multiplicative step coprime with n).
        let shuffled: Vec<u32> = (0..n).map(|k| ((k * 89 + 17) % n) as u32).collect();
        for (order, runs) in [&identity, &shuffled].into_iter().flat_map(|o| {
            [
                vec![(0, n)],
                vec![(3, n - 2)],
                vec![(5, 9), (9, 9), (20, 31), (40, 47)],
                vec![(0, 0)],
            ]
            .map(|runs| (o, runs))
        }) {
            let mut single = Single::default();
            if std::ptr::eq(order, &identity) {
                let particles = Particles {
                    radius: Radii::PerParticle(r.clone()),
                    ..Particles::empty(1, None)
                };
                single.build(&particles, &pos, law.origin, 1.0).unwrap();
            } else {
                single
                    .build_through(&pos, Some(&r), Some(order), law.origin, 1.0)
                    .unwrap();
            }
            let slot = |q: usize| order[q] as usize;
            let me = order.iter().position(|&i| i == 7).unwrap();
            for (ri, slack) in [(1.0, SLACK), (2.5, SLACK), (1.0, SLACK_MAX)] {
                macro_rules! same {
                    ($mono:literal, $fold:literal) => {{
                        let ka = law.hits_scalar_through::<$mono, $fold>(
                            exact, slot, &runs, me, pi, ri, &mut a,
                        );
                        // SAFETY: AVX2 checked above; eight spare entries.
                        let kc = unsafe {
                            law.hits_f32::<$mono, $fold>(&single, slack, &runs, me, pi, ri, &mut c)
                        };
                        let kept: Vec<u32> = c[..kc]
                            .iter()
                            .copied()
                            .filter(|&q| {
                                let q = slot(q as usize);
                                let d2 = law.d2::<$fold>(exact, q, pi);
                                let rj = if $mono { ri } else { r[q] };
                                let c = (ri + rj) * law.inflate;
                                d2 < c * c
                            })
                            .collect();
                        assert_eq!(&a[..ka], &kept[..], "{runs:?} {ri} {} {}", $mono, $fold);
                        ka
                    }};
                }
                let k = same!(true, true);
                same!(true, false);
                same!(false, true);
                same!(false, false);
                if runs == [(0, n)] && ri == 1.0 {
                    assert!(k > 3, "too few hits to mean anything");
                }
            }
        }
    }
}

/// The AVX2 pair sums are the portable ones bit for bit (force, largest
/// overlap, overlapping pairs, coincidence), also when whole groups of four
/// lie beyond the contact and are skipped, for partial groups, candidates
/// right at the contact distance or on the centre, one and many radii,
/// folded and plain separations, and without inflation (no skipping).
#[test]
fn avx2_pair_sums_equal_the_portable_ones() {
    #[cfg(target_arch = "x86_64")]
    {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        let grid =
            crate::grid::CellGrid::new([0.0; 3], [12.0, 10.0, 8.0], [true, true, false], 2.4);
        let mut st = crate::rng::CellStream::new(7, 8, 9);
        let n = 400;
        let mut pos: Vec<[f64; 3]> = (0..n)
            .map(|_| [12.0 * st.uniform(), 10.0 * st.uniform(), 8.0 * st.uniform()])
            .collect();
        let r: Vec<f64> = (0..n).map(|_| 0.4 + 0.6 * st.uniform()).collect();
        let pi = pos[0];
        pos[1] = [pi[0] + 2.0 * 1.001, pi[1], pi[2]]; // at the contact (mono)
        pos[2] = [pi[0], pi[1] + (2.0 * 1.001f64).next_down(), pi[2]]; // just inside
        pos[3] = [pi[0], pi[1], pi[2] + 2.0]; // at the real contact
        pos[4] = pi; // coincident
        let exact = Exact { pos: &pos, r: &r };
        let near: Vec<u32> = (1..n as u32)
            .filter(|&q| {
                MinImage::new(&grid)
                    .delta(&pi, &pos[q as usize])
                    .iter()
                    .map(|d| d * d)
                    .sum::<f64>()
                    < 9.0
            })
            .collect();
        let far: Vec<u32> = (5..n as u32).filter(|q| !near.contains(q)).collect();
        assert!(
            near.len() > 8 && far.len() > 40,
            "{} {}",
            near.len(),
            far.len()
        );
        let mut sets: Vec<Vec<u32>> = vec![near.clone(), far.clone(), vec![1, 2, 3]];
        // Far groups between near ones, and partial groups of 1 to 3.
        for cut in 1..8 {
            let mut v: Vec<u32> = far[..4 * cut].to_vec();
            v.extend(&near[..cut.min(near.len())]);
            v.extend(&far[4 * cut..4 * cut + cut % 4]);
            sets.push(v);
        }
        sets.push((1..n as u32).filter(|&q| q != 4).collect());
        sets.push((1..n as u32).collect());
        for inflate in [1.001, 1.0] {
            let law = PairLaw {
                inflate,
                scale: 1.0,
                r_min: 0.4,
                r_max: 1.0,
                image: MinImage::new(&grid),
                origin: grid.lo,
                slack: Some(SLACK),
                avx2: true,
                gravity: None,
            };
            for hits in &sets {
                for ri in [1.0, 0.7] {
                    macro_rules! same {
                        ($mono:literal, $fold:literal) => {{
                            let a = law.sum::<$mono, $fold>(exact, hits, pi, ri);
                            // SAFETY: AVX2 checked above.
                            let b = unsafe { law.sum_avx2::<$mono, $fold>(exact, hits, pi, ri) };
                            let bits = |x: ([f64; 3], f64, u64, bool)| {
                                (x.0.map(f64::to_bits), x.1.to_bits(), x.2, x.3)
                            };
                            assert_eq!(
                                bits(a),
                                bits(b),
                                "{hits:?} {ri} {inflate} {} {}",
                                $mono,
                                $fold
                            );
                        }};
                    }
                    same!(true, true);
                    same!(true, false);
                    same!(false, true);
                    same!(false, false);
                }
            }
        }
    }
}

/// The slack widens with the box's length in contact distances, and the
/// prefilter is off beyond the widest slack.
#[test]
fn slack_grows_with_the_box() {
    let geo = |r: f64| Geometry {
        inflate: 1.001,
        skin_cap: 0.0,
        limited: [true; 3],
        r_min: r,
        r_max: r,
        step: 0.1,
        scale: 1.0,
        seed: 1,
        gravity: None,
    };
    let grid = crate::grid::CellGrid::new([0.0; 3], [1.0; 3], [true; 3], 0.0024);
    assert_eq!(f32_slack(&grid, &geo(0.005)), Some(SLACK));
    let s = f32_slack(&grid, &geo(0.0001)).unwrap();
    assert!(s > SLACK && s <= SLACK_MAX, "{s}");
    assert_eq!(f32_slack(&grid, &geo(1e-6)), None);
}

/// The pair law with an inflation of 1e-3, the exact test alone and the
/// portable sums, for radii from `r_min` to 1.
fn exact_law(grid: &crate::grid::CellGrid, r_min: f64) -> PairLaw {
    PairLaw {
        inflate: 1.001,
        scale: 1.0,
        r_min,
        r_max: 1.0,
        image: MinImage::new(grid),
        origin: grid.lo,
        slack: None,
        avx2: false,
        gravity: None,
    }
}

/// The pair force is minus the gradient of the harmonic pair energy
/// `(c - |d|)^2 / 2` (checked by central differences), pushes the spheres
/// apart with `c - |d|`, and is zero from the inflated contact `c` on; the real overlap and the overlapping pair
/// are counted below the real contact only.
#[test]
fn the_pair_force_is_the_gradient_of_the_harmonic_energy() {
    let grid = crate::grid::CellGrid::new([0.0; 3], [10.0; 3], [false; 3], 2.4);
    let law = exact_law(&grid, 1.0);
    let c: f64 = 2.0 * 1.001;
    let energy = |d: [f64; 3]| {
        let d2: f64 = d.iter().map(|x| x * x).sum();
        if d2 < c * c {
            (c - d2.sqrt()).powi(2) / 2.0
        } else {
            0.0
        }
    };
    let pi = [5.0, 5.0, 5.0];
    for gap in [0.3, 1.0, 1.9, 1.999, 2.0005, 2.0025, 2.5] {
        let dir = [0.6, -0.48, 0.64]; // a unit vector
        let pj = [0, 1, 2].map(|k| pi[k] - gap * dir[k]);
        let pos = [pi, pj];
        let exact = Exact { pos: &pos, r: &[] };
        let (f, worst, ends, zero) = law.sum::<true, false>(exact, &[1], pi, 1.0);
        let d = [0, 1, 2].map(|k| pi[k] - pj[k]);
        let h = 1e-6;
        for k in 0..3 {
            let (mut up, mut down) = (d, d);
            up[k] += h;
            down[k] -= h;
            let grad = (energy(up) - energy(down)) / (2.0 * h);
            assert!(
                (f[k] + grad).abs() < 1e-8,
                "{gap} {k}: {} vs {}",
                f[k],
                -grad
            );
        }
        let along: f64 = (0..3).map(|k| f[k] * dir[k]).sum();
        if gap < c {
            assert!((along - (c - gap)).abs() < 1e-12, "{gap}: {along}");
        } else {
            assert_eq!(f, [0.0; 3], "{gap}: a force beyond the contact");
        }
        assert_eq!(ends, (gap < 2.0) as u64, "{gap}");
        assert!(
            ((worst - (2.0 - gap).max(0.0)).abs()) < 1e-12,
            "{gap}: {worst}"
        );
        assert!(!zero);
    }
}

/// With sizes the pair sum is exact in fixed point: the same bits for the
/// touching candidates in any order and with far candidates mixed in
/// (portable and AVX2), within a unit of the float sum, and the order
/// does matter to the float sum of the same terms (so the test can tell).
#[test]
fn sized_pair_sums_are_the_same_bits_in_any_order() {
    let grid = crate::grid::CellGrid::new([0.0; 3], [12.0, 10.0, 8.0], [true, true, false], 2.4);
    let mut st = crate::rng::CellStream::new(3, 1, 4);
    let n = 300;
    let pos: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            [
                6.0 + 3.0 * st.uniform(),
                5.0 + 3.0 * st.uniform(),
                4.0 + 3.0 * st.uniform(),
            ]
        })
        .collect();
    let r: Vec<f64> = (0..n).map(|_| 0.4 + 0.6 * st.uniform()).collect();
    let exact = Exact { pos: &pos, r: &r };
    let law = exact_law(&grid, 0.4);
    let (pi, ri) = (pos[0], r[0]);
    let all: Vec<u32> = (1..n as u32).collect();
    let touching: Vec<u32> = all
        .iter()
        .copied()
        .filter(|&q| law.sum::<false, false>(exact, &[q], pi, ri).0 != [0.0; 3])
        .collect();
    assert!(touching.len() > 20, "{}", touching.len());
    let mut reversed = touching.clone();
    reversed.reverse();
    let mut shuffled = all.clone();
    shuffled.sort_by_key(|&q| crate::rng::mix(9, q as u64));
    let bits = |x: [f64; 3]| x.map(f64::to_bits);
    let reference = law.sum::<false, false>(exact, &touching, pi, ri).0;
    for hits in [&reversed, &all, &shuffled] {
        assert_eq!(
            bits(law.sum::<false, false>(exact, hits, pi, ri).0),
            bits(reference)
        );
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 checked.
            let b = unsafe { law.sum_avx2::<false, false>(exact, hits, pi, ri) };
            assert_eq!(bits(b.0), bits(reference));
        }
    }
    // The float sums of the same terms (the pair law's, unrounded), in
    // several orders.
    let term = |q: u32| {
        let (pj, rj) = (pos[q as usize], r[q as usize]);
        let d = [0, 1, 2].map(|k| pi[k] - pj[k]);
        let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let s = ((ri + rj) * law.inflate / dist - 1.0)
            * super::pair::weight(ri.min(rj), 1.0 / law.r_min);
        d.map(|x| s * x)
    };
    let float = |hits: &[u32]| {
        hits.iter().fold([0.0f64; 3], |a, &q| {
            let t = term(q);
            [a[0] + t[0], a[1] + t[1], a[2] + t[2]]
        })
    };
    let forward = float(&touching);
    let unit = law.fixed_scale(ri).1;
    for k in 0..3 {
        assert!(
            (reference[k] - forward[k]).abs() <= touching.len() as f64 * unit,
            "{k}: {} against {}",
            reference[k],
            forward[k]
        );
    }
    let differs = (0..20u64).any(|seed| {
        let mut order = touching.clone();
        order.sort_by_key(|&q| crate::rng::mix(seed, q as u64));
        bits(float(&order)) != bits(forward)
    });
    assert!(
        differs,
        "the float sums agree in every order: no test of order"
    );
}
