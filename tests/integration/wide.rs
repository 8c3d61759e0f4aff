//! Relaxation of a size distribution so wide that a few large spheres hold
//! most of the volume (`lognormal:0.05,0.6`, box 3, target 0.6): the first
//! draw's margin falls short for some seeds (7, 13 and 20 of 1-20), and the
//! extra insertion rounds must still bring every run to the target.

use crate::common::*;
use std::time::Instant;

/// Relaxes the scene with `seed` in `dir`, asserting that it
/// reaches the target overlap-free; returns the progress text.
fn relax_wide(dir: &std::path::Path, seed: u64) -> String {
    let name = format!("wide{seed}.h5");
    let seed = seed.to_string();
    let args = [&wide_lognormal(&seed, "3,3,3")[..], &["-o", &name]].concat();
    let started = Instant::now();
    let out = ok(dir, &args);
    let file = read(&dir.join(&name));
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    eprintln!(
        "seed {seed}: {} spheres at {:.6} in {:.1} s",
        file.id.len(),
        file.packing_fraction,
        started.elapsed().as_secs_f64()
    );
    assert_eq!(file.algorithm, "relax");
    assert!(
        file.packing_fraction >= 0.6,
        "seed {seed}: {}",
        file.packing_fraction
    );
    assert!(stderr.contains("(reached)"), "seed {seed}: {stderr}");
    stderr
}

/// Seed 13 is the seed of 1-20 whose first draw falls furthest short
/// (0.5864): one extra round, then relaxation to 0.6 with no overlap.
#[test]
fn wide_lognormal_reaches_0_6_where_the_first_draw_falls_short() {
    let dir = tempdir();
    let stderr = relax_wide(dir.path(), 13);
    assert!(
        stderr.contains("less than the target 0.6: round 1 draws"),
        "{stderr}"
    );
    if let Some(ok) = independent_check(&dir.path().join("wide13.h5"), "1e-6") {
        assert!(ok, "check_packing rejects the relaxed packing");
    }
}

/// Seeds 1-20 of the same scene all reach 0.6, and exactly 7, 13 and 20
/// need an extra insertion round (9.1 s for the twenty in a release build
/// on two cores since relaxation runs on levels of cells).
#[test]
fn wide_lognormal_reaches_0_6_for_seeds_1_to_20() {
    let dir = tempdir();
    let short: Vec<u64> = (1..=20)
        .filter(|&seed| relax_wide(dir.path(), seed).contains("round 1 draws"))
        .collect();
    assert_eq!(short, [7, 13, 20]);
}
