//! Settling under gravity (`--gravity`, issue 9's "dropping"): a bed of one
//! size is dense below its free surface, holds no overlap and no floating
//! sphere, and reports the same bed on any rank and thread count (bad
//! values of the option: `bad_input::gravity`).

use crate::common::*;
use std::f64::consts::PI;

/// About 730 spheres of radius 1 that settle onto the floor of a box 40
/// high (periodic sideways): a bed about ten diameters deep.
const BED: &[&str] = &[
    "--box",
    "16,16,40",
    "--radius",
    "1",
    "--periodic",
    "xy",
    "--target-fraction",
    "0.3",
    "--gravity",
    "z",
];

/// The solid fraction of the written spheres between heights `a` and `b`
/// (exact slices of each sphere), over the box's cross-section `area`.
fn fraction_between(f: &packgen::write::PackingFile, a: f64, b: f64, area: f64) -> f64 {
    let below = |r: f64, t: f64| {
        let t = t.clamp(-r, r);
        PI * (r * r * t - t * t * t / 3.0)
    };
    let solid: f64 = f
        .position
        .iter()
        .zip(&f.radius)
        .map(|(p, &r)| below(r, b - p[2]) - below(r, a - p[2]))
        .sum();
    solid / (area * (b - a))
}

#[test]
fn a_settled_bed_is_dense_below_its_surface_and_the_same_on_1_2_3_4_ranks() {
    let dir = tempdir();
    let mut args = BED.to_vec();
    args.extend(["-q", "-o", "bed.h5", "--threads", "1"]);
    ok(dir.path(), &args);
    let f = read(&dir.path().join("bed.h5"));
    let [bulk, surface, height] = f.bed.expect("a settled run records its bed");
    assert!(f.id.len() > 600, "{} spheres", f.id.len());
    // Measured independently here: the slabs at least two diameters above
    // the floor and below the surface.
    let mine = fraction_between(&f, 4.0, surface - 4.0, 16.0 * 16.0);
    eprintln!(
        "bed: {} spheres, bulk {bulk:.4} (recomputed {mine:.4}), surface {surface:.3}, height {height:.3}",
        f.id.len()
    );
    assert!(bulk >= 0.60, "bulk fraction {bulk}");
    assert!(
        mine >= 0.60,
        "bulk fraction recomputed from the spheres {mine}"
    );
    // A bed, not a box full: about 0.3 x 40 / 0.63 = 19 high.
    assert!(surface > 12.0 && surface < 26.0, "surface {surface}");
    assert!(
        (height - surface).abs() < 4.0,
        "height {height}, surface {surface}"
    );
    // Nothing floats above the surface; the floor is covered.
    let top = f.position.iter().map(|p| p[2]).fold(0.0, f64::max);
    assert!(
        top < surface + 2.0,
        "a sphere at {top} above the surface {surface}"
    );
    let on_floor = f.position.iter().filter(|p| p[2] < 1.0 + 1e-6).count();
    assert!(on_floor > 30, "{on_floor} spheres on the floor");
    if let Some(good) = independent_check(&dir.path().join("bed.h5"), "1e-6") {
        assert!(good, "check_packing fails on the bed");
    }
    let mut two = BED.to_vec();
    two.extend(["-q", "-o", "t2.h5", "--threads", "2"]);
    ok(dir.path(), &two);
    let t2 = read(&dir.path().join("t2.h5"));
    assert_same_particles(&f, &t2, "bed: 1 vs 2 threads");
    assert_eq!(
        t2.bed.map(|b| b.map(f64::to_bits)),
        f.bed.map(|b| b.map(f64::to_bits))
    );
    let Some(mpirun) = mpirun("the rank part of the bed test") else {
        return;
    };
    for ranks in 2..=4 {
        let name = format!("n{ranks}.h5");
        let file = packing_on_ranks(&mpirun, dir.path(), ranks, "1", BED, &name);
        assert_same_particles(&f, &file, &format!("bed: 1 vs {ranks} ranks"));
        let bits = |b: Option<[f64; 3]>| b.map(|b| b.map(f64::to_bits));
        assert_eq!(bits(file.bed), bits(f.bed), "bed figures on {ranks} ranks");
    }
}
