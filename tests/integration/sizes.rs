//! The size distribution is honoured (issue 9): the radii a relaxation
//! writes follow the requested law, with walls as in a periodic box. A
//! centre drawn uniformly would keep a sphere of radius `r` inside the walls
//! with probability `Π (1 - 2 r / L)`; insertion draws from the law tilted
//! against that (`src/insert.rs`, `WallTilt`), so the kept radii are the
//! law's. Deletion keeps smaller spheres by design and is not tested here
//! (`sieve::deletion_with_a_table_is_biased_to_small_spheres_and_says_so`).

use crate::common::*;
use packgen::psd::SizeDistribution;

/// The four laws, their radii between about 0.05 and 0.8, in a box of 8
/// (with walls the largest radius fits in 80 % of each axis, the smallest
/// in 99 %: the thinning a KS test sees at these sample sizes), and the
/// sieve table of `examples/` (radii 0.125 to 0.355) in a box of 5.
const LAWS: &[(&str, &str)] = &[
    ("uniform:0.1,0.5", "8,8,8"),
    ("normal:0.3,0.06", "8,8,8"),
    ("lognormal:0.25,0.3", "8,8,8"),
    ("discrete:0.15@0.5,0.45@0.5", "8,8,8"),
    ("table:", "5,5,5"),
];

/// Kolmogorov-Smirnov distance of `radii` from `cdf`, over the distinct
/// values (a discrete law's ties compare the steps, its left and right
/// limits).
pub(crate) fn ks_distance(radii: &[f64], cdf: impl Fn(f64) -> f64) -> f64 {
    let mut r = radii.to_vec();
    r.sort_by(f64::total_cmp);
    let n = r.len() as f64;
    let mut d = 0.0f64;
    let mut k = 0;
    while k < r.len() {
        let x = r[k];
        let end = k + r[k..].partition_point(|&y| y == x);
        let left = cdf(x * (1.0 - 1e-12));
        d = d.max((k as f64 / n - left).abs());
        d = d.max((end as f64 / n - cdf(x)).abs());
        k = end;
    }
    d
}

/// The asymptotic p-value of a KS distance `d` over `n` draws (Kolmogorov's
/// series with Stephens' small-sample factor). For a discrete law it is
/// conservative (the true p-value is larger).
pub(crate) fn ks_p_value(d: f64, n: usize) -> f64 {
    let sn = (n as f64).sqrt();
    let l = (sn + 0.12 + 0.11 / sn) * d;
    if l < 0.2 {
        return 1.0;
    }
    let p: f64 = (1..=100)
        .map(|k| {
            let k = k as f64;
            let sign = if k % 2.0 == 1.0 { 2.0 } else { -2.0 };
            sign * (-2.0 * k * k * l * l).exp()
        })
        .sum();
    p.clamp(0.0, 1.0)
}

#[test]
fn ks_test_rejects_what_it_should() {
    // Its own check: uniform draws pass against their law and fail against
    // a law thinned like the walls thin it.
    let n = 4000;
    let radii: Vec<f64> = (0..n)
        .map(|k| 0.1 + 0.4 * (k as f64 + 0.5) / n as f64)
        .collect();
    let law = |r: f64| ((r - 0.1) / 0.4).clamp(0.0, 1.0);
    assert!(ks_p_value(ks_distance(&radii, law), n) > 0.99);
    let thinned: Vec<f64> = radii
        .iter()
        .copied()
        .filter(|&r| ((r * 1e6) as u64 % 1000) as f64 / 1000.0 < (1.0 - 2.0 * r / 8.0).powi(3))
        .collect();
    let p = ks_p_value(ks_distance(&thinned, law), thinned.len());
    assert!(p < 0.01, "{p}");
}

#[test]
fn relaxed_radii_follow_the_requested_law_with_walls_and_periodic() {
    let dir = tempdir();
    let table = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/sieve.csv");
    for &(spec, edges) in LAWS {
        let law = match spec {
            "table:" => format!("table:{table}"),
            _ => spec.to_string(),
        };
        let law = law.as_str();
        let sizes = SizeDistribution::parse(law, None).unwrap();
        for periodic in ["none", "xyz"] {
            let out = format!("{}-{periodic}.h5", law.split(':').next().unwrap());
            ok(
                dir.path(),
                &[
                    "--box",
                    edges,
                    "--psd",
                    law,
                    "--periodic",
                    periodic,
                    "--target-fraction",
                    "0.5",
                    "-q",
                    "-o",
                    &out,
                ],
            );
            let f = read(&dir.path().join(&out));
            let n = f.radius.len();
            let p = ks_p_value(ks_distance(&f.radius, |r| sizes.cdf(r)), n);
            let mean = f.radius.iter().sum::<f64>() / n as f64;
            eprintln!(
                "{law}, periodic {periodic}: {n} spheres, mean radius {mean:.4}, KS p {p:.3}"
            );
            assert!(n > 1000, "{law}, {periodic}: {n}");
            assert!(p >= 0.01, "{law}, periodic {periodic}: KS p = {p} over {n}");
        }
    }
}
