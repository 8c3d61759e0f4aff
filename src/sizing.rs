//! `--count N`: the box that holds about N spheres.
//!
//! The rule: the box volume is `V = N * mean_volume / phi`, where
//! `mean_volume` is the number-weighted mean sphere volume of the size
//! distribution and `phi` the packing fraction the scene is expected to
//! reach: its target fraction when it has one (relaxation and deletion to a
//! target end at the target), otherwise [`expected_fraction`] of its
//! algorithm. Without `--box` the box is a cube of volume `V`; with `--box`
//! the given edges are proportions, scaled by one common factor to volume `V`
//! (so `--box 2,1,1 --count N` is twice as long in x as in y and z).
//!
//! Relaxation (targets above 0.30) draws exactly the spheres `phi * V`
//! needs, so it meets the count to a sphere or so. Deletion is approximate:
//! without a target the algorithms' fractions are measured at their default
//! insertion fractions in large boxes (see the README's tables), and walls
//! and other insertion fractions move them by a few percent; with a size
//! distribution deletion keeps the smaller spheres preferentially, so the
//! kept spheres are more (by 75% for `uniform:0.5,1.0` with algorithm 2)
//! than the number-weighted mean volume predicts.

use crate::error::{Error, Result};
use crate::scene::Algorithm;

/// The option, as errors name it.
pub const FIELD: &str = "count (--count)";

/// Largest `--count` accepted (beyond what any machine packgen runs on holds).
pub const MAX_COUNT: f64 = 1e13;

/// The packing fraction an algorithm reaches without a target, at its default
/// insertion fraction in a large box (README: 0.276 for algorithm 1 and 0.30
/// for algorithm 2 at F = 5, 0.39 for priority at F = 30).
pub fn expected_fraction(algorithm: Algorithm) -> f64 {
    match algorithm {
        Algorithm::Greedy => 0.276,
        Algorithm::MinOverlaps => 0.30,
        Algorithm::Priority => 0.39,
        // Relaxation always has a target (the scene requires one).
        Algorithm::Relax => 0.30,
    }
}

/// Parses a count: a whole number in [1, MAX_COUNT], also written as `1e6`.
pub fn parse_count(value: f64) -> Result<u64> {
    if (1.0..=MAX_COUNT).contains(&value) && value.fract() == 0.0 {
        Ok(value as u64)
    } else {
        Err(Error::invalid(
            FIELD,
            format!("must be a whole number of spheres in [1, {MAX_COUNT:e}], got {value}"),
        ))
    }
}

/// The box edges for `count` spheres of `mean_volume` at packing fraction
/// `fraction`, with the proportions of `aspect` (a cube when `None`).
pub fn box_for_count(
    count: u64,
    aspect: Option<[f64; 3]>,
    mean_volume: f64,
    fraction: f64,
) -> [f64; 3] {
    let volume = count as f64 * mean_volume / fraction;
    let shape = aspect.unwrap_or([1.0; 3]);
    // `libm`'s cube root, not the C library's: the box is the same bits on
    // every platform.
    let scale = libm::cbrt(volume / shape.iter().product::<f64>());
    shape.map(|l| l * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volume_and_proportions() {
        let v = 4.0 / 3.0 * std::f64::consts::PI;
        let cube = box_for_count(1000, None, v, 0.25);
        let volume: f64 = cube.iter().product();
        assert!((volume / (1000.0 * v / 0.25) - 1.0).abs() < 1e-12);
        assert_eq!(cube[0], cube[1]);
        assert_eq!(cube[1], cube[2]);
        let b = box_for_count(1000, Some([4.0, 2.0, 1.0]), v, 0.25);
        assert!((b.iter().product::<f64>() / volume - 1.0).abs() < 1e-12);
        assert!((b[0] / b[1] - 2.0).abs() < 1e-12 && (b[1] / b[2] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn counts_are_whole_and_positive() {
        assert_eq!(parse_count(1e6).unwrap(), 1_000_000);
        assert_eq!(parse_count(1.0).unwrap(), 1);
        for bad in [0.0, -5.0, 2.5, f64::NAN, f64::INFINITY, 1e14] {
            let e = parse_count(bad).unwrap_err();
            assert!(e.to_string().contains("--count"), "{bad}: {e}");
        }
    }
}
