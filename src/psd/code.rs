//! The 16-bit radius code of the candidate store: a table of at most 65 536
//! radii, and every candidate's radius is one of them.
//!
//! Deletion holds 10^9 candidates per rank, so 8 bytes of radius each would
//! be more than the rest of a candidate (6 bytes of offsets). A drawn
//! radius is snapped to the nearest radius of the table before its centre
//! is drawn (so the wall test sees the radius that is stored), and that
//! radius, an exact f64, is what every test and the output use. For a
//! discrete law the table is its radii, so nothing moves; otherwise it is
//! a geometric grid from the smallest radius to the largest (both exact),
//! a ratio of (hi / lo)^(1 / 65 535) between neighbours: for a 1:120 range
//! 7.3e-5, so a radius moves by at most 3.7e-5 of itself.

use super::{Law, SizeDistribution};

/// Radii a code can name.
const CODES: usize = 1 << 16;

/// The table of radii a candidate's 16-bit code indexes.
#[derive(Debug, Clone, PartialEq)]
pub struct RadiusCode {
    /// Ascending; at most [`CODES`].
    values: Vec<f64>,
    /// For a geometric table, `lo` and `(CODES - 1) / ln(hi / lo)`: a
    /// radius's code is then found next to `scale * ln(r / lo)` instead of
    /// by a search of the whole table.
    geometric: Option<(f64, f64)>,
}

impl RadiusCode {
    /// The code of a polydisperse distribution (None: one radius).
    pub fn of(sizes: &SizeDistribution) -> Option<Self> {
        let SizeDistribution::Poly(p) = sizes else {
            return None;
        };
        let values: Vec<f64> = match &p.law {
            Law::Discrete { radii, .. } => radii
                .iter()
                .copied()
                .filter(|r| (p.lo..=p.hi).contains(r))
                .collect(),
            _ => {
                let span = libm::log(p.hi / p.lo);
                let last = (CODES - 1) as f64;
                (0..CODES)
                    .map(|k| match k {
                        0 => p.lo,
                        k if k == CODES - 1 => p.hi,
                        k => (p.lo * libm::exp(span * (k as f64 / last))).clamp(p.lo, p.hi),
                    })
                    .collect()
            }
        };
        let mut code = Self::from_values(values);
        if code.values.len() == CODES {
            code.geometric = Some((p.lo, (CODES - 1) as f64 / libm::log(p.hi / p.lo)));
        }
        Some(code)
    }

    /// The code of the given radii (at most 65 536 distinct ones).
    pub fn from_values(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        values.dedup();
        assert!(!values.is_empty() && values.len() <= CODES);
        RadiusCode {
            values,
            geometric: None,
        }
    }

    /// The code of the table radius nearest `r` (the lower one on a tie).
    pub fn encode(&self, r: f64) -> u16 {
        let v = &self.values;
        // The first value at or above r: searched for near the geometric
        // guess (the table is exact, the guess need not be), else in all.
        let above = match self.geometric {
            Some((lo, scale)) => {
                let guess = (scale * libm::log(r / lo)).clamp(0.0, (v.len() - 1) as f64) as usize;
                let (mut a, mut b) = (guess.saturating_sub(2), (guess + 3).min(v.len()));
                if a > 0 && v[a] >= r {
                    a = 0;
                }
                if b < v.len() && v[b - 1] < r {
                    b = v.len();
                }
                a + v[a..b].partition_point(|&x| x < r)
            }
            None => v.partition_point(|&x| x < r),
        }
        .min(v.len() - 1);
        let k = if above > 0 && r - v[above - 1] <= v[above] - r {
            above - 1
        } else {
            above
        };
        k as u16
    }

    /// The table radius nearest `r`.
    #[inline]
    pub fn snap(&self, r: f64) -> f64 {
        self.value(self.encode(r))
    }

    /// The radius of code `k`.
    #[inline]
    pub fn value(&self, k: u16) -> f64 {
        self.values[k as usize]
    }

    /// The table (indexed by code).
    #[inline]
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

/// Draws radii from a distribution, snapped to its code.
#[derive(Debug, Clone)]
pub struct Sampler<'a> {
    pub sizes: &'a SizeDistribution,
    code: Option<RadiusCode>,
}

impl<'a> Sampler<'a> {
    pub fn new(sizes: &'a SizeDistribution) -> Self {
        Sampler {
            sizes,
            code: RadiusCode::of(sizes),
        }
    }

    /// One radius from `stream`, snapped.
    #[inline]
    pub fn sample(&self, stream: &mut crate::rng::CellStream) -> f64 {
        let r = self.sizes.sample(stream);
        self.code.as_ref().map_or(r, |code| code.snap(r))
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
        assert_eq!(code.values().len(), CODES);
        assert_eq!((code.values()[0], *code.values().last().unwrap()), (lo, hi));
        assert!(code.values().windows(2).all(|w| w[0] < w[1]));
        let ratio = libm::pow(hi / lo, 1.0 / (CODES - 1) as f64);
        for k in 0..=1000 {
            let r = lo * libm::pow(hi / lo, k as f64 / 1000.0);
            let q = code.value(code.encode(r));
            assert!((lo..=hi).contains(&q));
            assert!(
                (q / r - 1.0).abs() <= 0.5 * (ratio - 1.0) * 1.000001,
                "{r} -> {q}"
            );
            // The snapped radius is its own code's radius.
            assert_eq!(code.value(code.encode(q)), q);
            // The geometric guess finds what a search of the whole table does.
            let plain = RadiusCode::from_values(code.values().to_vec());
            for x in [r, q, r * 1.00001, r * 0.99999, lo * 0.5, hi * 2.0] {
                assert_eq!(code.encode(x), plain.encode(x), "{x}");
            }
        }
    }

    #[test]
    fn a_discrete_law_keeps_its_radii_exactly() {
        let sizes = SizeDistribution::parse("discrete:0.1@0.998,1.0@0.002", None).unwrap();
        let code = RadiusCode::of(&sizes).unwrap();
        assert_eq!(code.values(), &[0.1, 1.0]);
        assert_eq!(code.value(code.encode(0.1)), 0.1);
        assert_eq!(code.value(code.encode(1.0)), 1.0);
        assert!(RadiusCode::of(&SizeDistribution::Mono(1.0)).is_none());
    }
}
