//! The 16-bit radius code of the candidate store: every candidate's radius
//! is one of at most 65 536 radii, and the store holds which.
//!
//! Deletion holds 10^9 candidates per rank, so 8 bytes of radius each would
//! be more than the rest of a candidate (6 bytes of offsets). A drawn
//! radius is snapped to the nearest coded radius before its centre is
//! drawn (so the wall test sees the radius that is stored), and that
//! radius, an exact f64, is what every test and the output use. For a
//! discrete law the coded radii are its radii, so nothing moves. Otherwise
//! they are the evenly spaced grid `min(lo + k * step, hi)`, `step = (hi -
//! lo) / 65 535`, computed (not looked up) where it is read: a radius moves
//! by at most `step / 2`, 4.2e-6 for `lognormal:0.05,0.6` (radii 0.0045 to
//! 0.55: 9.2e-4 of the smallest radius, 8.3e-5 of the median).

use super::{Law, SizeDistribution};

/// Radii a code can name.
const CODES: usize = 1 << 16;

/// How codes name radii.
#[derive(Debug, Clone, PartialEq)]
pub enum RadiusCode {
    /// `min(lo + k * step, hi)`.
    Grid { lo: f64, step: f64, hi: f64 },
    /// The k-th of these (ascending, at most 65 536).
    Table(Vec<f64>),
}

impl RadiusCode {
    /// The code of a polydisperse distribution (None: one radius).
    pub fn of(sizes: &SizeDistribution) -> Option<Self> {
        let SizeDistribution::Poly(p) = sizes else {
            return None;
        };
        Some(match &p.law {
            Law::Discrete { radii, .. } => Self::from_values(
                radii
                    .iter()
                    .copied()
                    .filter(|r| (p.lo..=p.hi).contains(r))
                    .collect(),
            ),
            _ => RadiusCode::Grid {
                lo: p.lo,
                step: (p.hi - p.lo) / (CODES - 1) as f64,
                hi: p.hi,
            },
        })
    }

    /// The code naming exactly the given radii (at most 65 536 distinct).
    pub fn from_values(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        values.dedup();
        assert!(!values.is_empty() && values.len() <= CODES);
        RadiusCode::Table(values)
    }

    /// The code of the radius nearest `r` (the lower one on a tie).
    pub fn encode(&self, r: f64) -> u16 {
        let (near, last) = match self {
            RadiusCode::Grid { lo, step, .. } => {
                let guess = ((r - lo) / step).round().clamp(0.0, (CODES - 1) as f64) as usize;
                (guess, CODES - 1)
            }
            RadiusCode::Table(v) => (v.partition_point(|&x| x < r), v.len() - 1),
        };
        // The guess is the nearest or next to it.
        let ks = near.saturating_sub(1)..=(near + 1).min(last);
        let distance = |k: usize| (self.value(k as u16) - r).abs();
        ks.min_by(|&a, &b| distance(a).total_cmp(&distance(b)))
            .expect("a code") as u16
    }

    /// The coded radius nearest `r`.
    #[inline]
    pub fn snap(&self, r: f64) -> f64 {
        self.value(self.encode(r))
    }

    /// The radius of code `k`.
    #[inline(always)]
    pub fn value(&self, k: u16) -> f64 {
        match self {
            RadiusCode::Grid { lo, step, hi } => (lo + k as f64 * step).min(*hi),
            RadiusCode::Table(v) => v[k as usize],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_continuous_law_codes_within_its_range_and_close() {
        let sizes = SizeDistribution::parse("lognormal:0.05,0.6", None).unwrap();
        let code = RadiusCode::of(&sizes).unwrap();
        let (lo, hi) = (sizes.r_min(), sizes.r_max());
        let RadiusCode::Grid { step, .. } = code else {
            panic!("{code:?}")
        };
        assert_eq!(code.value(0), lo);
        assert!(code.value(u16::MAX) <= hi && code.value(u16::MAX) > hi - step);
        assert!((1..=u16::MAX).all(|k| code.value(k - 1) < code.value(k)));
        for k in 0..=1000 {
            let r = lo + (hi - lo) * k as f64 / 1000.0;
            let q = code.snap(r);
            assert!((lo..=hi).contains(&q));
            assert!((q - r).abs() <= 0.5 * step * (1.0 + 1e-9), "{r} -> {q}");
            // No other coded radius is nearer.
            let k = code.encode(r);
            for other in [k.saturating_sub(1), k.saturating_add(1)] {
                assert!((code.value(other) - r).abs() >= (q - r).abs());
            }
            // The snapped radius is its own code's radius.
            assert_eq!(code.snap(q), q);
        }
        assert_eq!(code.snap(0.5 * lo), lo);
        assert_eq!(code.snap(2.0 * hi), code.value(u16::MAX));
    }

    #[test]
    fn a_discrete_law_keeps_its_radii_exactly() {
        let sizes = SizeDistribution::parse("discrete:0.1@0.998,1.0@0.002", None).unwrap();
        let code = RadiusCode::of(&sizes).unwrap();
        assert_eq!(code, RadiusCode::Table(vec![0.1, 1.0]));
        assert_eq!(code.snap(0.1), 0.1);
        assert_eq!(code.snap(1.0), 1.0);
        assert_eq!(code.snap(0.5), 0.1);
        assert!(RadiusCode::of(&SizeDistribution::Mono(1.0)).is_none());
    }
}
