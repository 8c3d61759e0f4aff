//! Particle size distributions: what radius a candidate gets, the largest
//! radius (which sizes the cell grid) and the mean sphere volume (which turns
//! an insertion fraction into a candidate count). All sizes are radii.
//! `exp` and `log` come from the pure-Rust `libm` crate (and powers are
//! written as products), so the radii do not depend on the C library.
//!
//! [`table`] reads sieve curves (`table:FILE.csv`); [`passing`] computes the
//! d10/d50/d90 by mass of the radii a run wrote.

pub mod code;
pub mod passing;
pub mod table;

use crate::error::{Error, Result};
use crate::rng::CellStream;
pub use code::RadiusCode;
use std::f64::consts::PI;
use std::path::Path;
pub use table::{Basis, Table};

/// A distribution of radii, truncated to `[lo, hi]`.
#[derive(Debug, Clone, PartialEq)]
pub enum SizeDistribution {
    /// Every sphere has the same radius: no radius is sampled or stored.
    Mono(f64),
    /// Any other law, truncated to a finite positive interval.
    Poly(PolyDistribution),
}

/// A polydisperse law and its truncation.
#[derive(Debug, Clone, PartialEq)]
pub struct PolyDistribution {
    pub law: Law,
    /// Smallest radius drawn.
    pub lo: f64,
    /// Largest radius drawn.
    pub hi: f64,
    mean_volume: f64,
}

/// The untruncated law of a polydisperse distribution.
#[derive(Debug, Clone, PartialEq)]
pub enum Law {
    Uniform {
        min: f64,
        max: f64,
    },
    Normal {
        mean: f64,
        sd: f64,
    },
    LogNormal {
        median: f64,
        sigma: f64,
    },
    /// Radii with number fractions (cumulative, last = 1).
    Discrete {
        radii: Vec<f64>,
        cumulative: Vec<f64>,
    },
    /// A sieve curve read from a file (diameters; see [`table`]).
    Table(Box<Table>),
}

const FIELD: &str = "size distribution (--psd)";
/// Samples with a lower acceptance than this are refused: the clip or the
/// parameters leave (almost) no positive support.
const MIN_ACCEPTANCE: f64 = 1e-3;
/// Unbounded laws are cut this many standard deviations (log-space for
/// lognormal) from the centre unless `--psd-clip` says otherwise.
const DEFAULT_TAIL_SIGMAS: f64 = 4.0;

fn volume(r: f64) -> f64 {
    4.0 / 3.0 * PI * r * r * r
}

/// Draws of the fixed stream that estimates the moments with no closed form.
const MOMENT_DRAWS: usize = 200_000;

fn positive(field: &str, what: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(
            field,
            format!("{what} must be a positive finite number, got {v}"),
        ))
    }
}

fn numbers(field: &str, text: &str, count: usize, form: &str) -> Result<Vec<f64>> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != count {
        return Err(Error::invalid(
            field,
            format!("expected {form}, got '{text}'"),
        ));
    }
    parts
        .iter()
        .map(|p| {
            p.parse::<f64>().map_err(|_| {
                Error::invalid(field, format!("'{p}' is not a number (expected {form})"))
            })
        })
        .collect()
}

impl SizeDistribution {
    /// Parses `uniform:RMIN,RMAX`, `normal:MEAN,SD`, `lognormal:MEDIAN,SIGMA`
    /// or `discrete:R1@W1,R2@W2,...`, with an optional clip `(RMIN, RMAX)`.
    pub fn parse(spec: &str, clip: Option<[f64; 2]>) -> Result<Self> {
        Self::parse_with(spec, clip, None)
    }

    /// [`parse`](Self::parse), and also `table:FILE` (a sieve curve, read
    /// now; a relative path is relative to the working directory) whose
    /// percentages count `basis` (mass by default). A basis or a clip given
    /// with a law they do not apply to is an error.
    pub fn parse_with(spec: &str, clip: Option<[f64; 2]>, basis: Option<Basis>) -> Result<Self> {
        let (kind, args) = spec.split_once(':').ok_or_else(|| {
            Error::invalid(
                FIELD,
                format!(
                    "'{spec}' is not KIND:PARAMS; KIND is uniform, normal, lognormal, discrete or table"
                ),
            )
        })?;
        if kind.trim() == "table" {
            if clip.is_some() {
                return Err(Error::invalid(
                    "size clip (--psd-clip)",
                    "does not apply to a table (its rows bound the diameters; edit the table instead)",
                ));
            }
            return Ok(Self::from_table(Table::read(
                Path::new(args.trim()),
                basis.unwrap_or_default(),
            )?));
        }
        if basis.is_some() {
            return Err(Error::invalid(
                "size basis (--psd-basis)",
                "applies only to a sieve table (--psd table:FILE); the other laws are by number",
            ));
        }
        let law = match kind.trim() {
            "uniform" => {
                let v = numbers(FIELD, args, 2, "uniform:RMIN,RMAX")?;
                let min = positive(FIELD, "uniform RMIN", v[0])?;
                let max = positive(FIELD, "uniform RMAX", v[1])?;
                if max < min {
                    return Err(Error::invalid(
                        FIELD,
                        format!("uniform RMAX ({max}) is below RMIN ({min})"),
                    ));
                }
                Law::Uniform { min, max }
            }
            "normal" => {
                let v = numbers(FIELD, args, 2, "normal:MEAN,SD")?;
                if !v[0].is_finite() {
                    return Err(Error::invalid(
                        FIELD,
                        format!("normal MEAN must be finite, got {}", v[0]),
                    ));
                }
                Law::Normal {
                    mean: v[0],
                    sd: positive(FIELD, "normal SD", v[1])?,
                }
            }
            "lognormal" => {
                let v = numbers(FIELD, args, 2, "lognormal:MEDIAN,SIGMA")?;
                Law::LogNormal {
                    median: positive(FIELD, "lognormal MEDIAN", v[0])?,
                    sigma: positive(FIELD, "lognormal SIGMA", v[1])?,
                }
            }
            "discrete" => Self::parse_discrete(args)?,
            other => {
                return Err(Error::invalid(
                    FIELD,
                    format!(
                    "unknown distribution '{other}'; allowed: uniform, normal, lognormal, discrete, table"
                ),
                ))
            }
        };
        Self::truncate(law, clip)
    }

    /// The distribution of a checked sieve table.
    pub fn from_table(table: Table) -> Self {
        SizeDistribution::Poly(PolyDistribution {
            lo: 0.5 * table.d_min(),
            hi: 0.5 * table.d_max(),
            mean_volume: PI / 6.0 * table.mean_d3(),
            law: Law::Table(Box::new(table)),
        })
    }

    /// The sieve table this distribution draws from, if any.
    pub fn table(&self) -> Option<&Table> {
        match self {
            SizeDistribution::Poly(PolyDistribution {
                law: Law::Table(t), ..
            }) => Some(t),
            _ => None,
        }
    }

    fn parse_discrete(args: &str) -> Result<Law> {
        let mut radii = Vec::new();
        let mut weights = Vec::new();
        for item in args.split(',') {
            let (r, w) = item.split_once('@').ok_or_else(|| {
                Error::invalid(FIELD, format!("discrete entry '{item}' is not R@W"))
            })?;
            let r: f64 = r
                .trim()
                .parse()
                .map_err(|_| Error::invalid(FIELD, format!("'{r}' is not a radius")))?;
            let w: f64 = w
                .trim()
                .parse()
                .map_err(|_| Error::invalid(FIELD, format!("'{w}' is not a weight")))?;
            radii.push(positive(FIELD, "discrete radius", r)?);
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::invalid(
                    FIELD,
                    format!("discrete weight must be >= 0, got {w}"),
                ));
            }
            weights.push(w);
        }
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            return Err(Error::invalid(FIELD, "discrete weights sum to zero"));
        }
        let mut acc = 0.0;
        let cumulative = weights
            .iter()
            .map(|w| {
                acc += w / total;
                acc
            })
            .collect();
        Ok(Law::Discrete { radii, cumulative })
    }

    fn truncate(law: Law, clip: Option<[f64; 2]>) -> Result<Self> {
        let (natural_lo, natural_hi) = match &law {
            Law::Uniform { min, max } => (*min, *max),
            Law::Normal { mean, sd } => (
                (mean - DEFAULT_TAIL_SIGMAS * sd)
                    .max(mean.abs() * 1e-3)
                    .max(f64::MIN_POSITIVE),
                mean + DEFAULT_TAIL_SIGMAS * sd,
            ),
            Law::LogNormal { median, sigma } => (
                median * libm::exp(-DEFAULT_TAIL_SIGMAS * sigma),
                median * libm::exp(DEFAULT_TAIL_SIGMAS * sigma),
            ),
            Law::Discrete { radii, .. } => (
                radii.iter().cloned().fold(f64::INFINITY, f64::min),
                radii.iter().cloned().fold(0.0, f64::max),
            ),
            Law::Table(t) => (0.5 * t.d_min(), 0.5 * t.d_max()),
        };
        let (mut lo, mut hi) = (natural_lo, natural_hi);
        if let Some([clo, chi]) = clip {
            let field = "size clip (--psd-clip)";
            positive(field, "RMIN", clo)?;
            positive(field, "RMAX", chi)?;
            if chi <= clo {
                return Err(Error::invalid(
                    field,
                    format!("RMAX ({chi}) must exceed RMIN ({clo})"),
                ));
            }
            // An explicit clip replaces the default tails of unbounded laws.
            if matches!(law, Law::Normal { .. } | Law::LogNormal { .. }) {
                lo = clo;
                hi = chi;
            } else {
                lo = lo.max(clo);
                hi = hi.min(chi);
            }
        }
        if !(hi > 0.0 && hi >= lo) {
            return Err(Error::invalid(
                FIELD,
                format!("no positive radii remain in [{lo}, {hi}]"),
            ));
        }
        let (mass, moment3) = match &law {
            Law::Discrete { radii, cumulative } => {
                let mut prev = 0.0;
                let (mut m, mut v) = (0.0, 0.0);
                for (r, c) in radii.iter().zip(cumulative) {
                    if *r >= lo && *r <= hi {
                        m += c - prev;
                        v += (c - prev) * volume(*r);
                    }
                    prev = *c;
                }
                (m, if m > 0.0 { v / m } else { 0.0 })
            }
            _ => integrate(&law, lo, hi),
        };
        if mass < MIN_ACCEPTANCE {
            return Err(Error::invalid(
                FIELD,
                format!("the distribution has almost no mass ({mass:.2e}) in the radii [{lo}, {hi}]; check its parameters and --psd-clip"),
            ));
        }
        Ok(SizeDistribution::Poly(PolyDistribution {
            law,
            lo,
            hi,
            mean_volume: moment3,
        }))
    }

    /// The largest radius that can be drawn.
    pub fn r_max(&self) -> f64 {
        match self {
            SizeDistribution::Mono(r) => *r,
            SizeDistribution::Poly(p) => p.hi,
        }
    }

    /// The smallest radius that can be drawn.
    pub fn r_min(&self) -> f64 {
        match self {
            SizeDistribution::Mono(r) => *r,
            SizeDistribution::Poly(p) => p.lo,
        }
    }

    /// The number fraction of drawn radii at most `r`: the law within its
    /// truncation, which the radii a relaxation writes follow (the
    /// goodness-of-fit tests compare them with it).
    pub fn cdf(&self, r: f64) -> f64 {
        let p = match self {
            SizeDistribution::Mono(m) => return if r >= *m { 1.0 } else { 0.0 },
            SizeDistribution::Poly(p) => p,
        };
        let normal = |z: f64| 0.5 * (1.0 + libm::erf(z / std::f64::consts::SQRT_2));
        let law = |x: f64| match &p.law {
            Law::Uniform { min, max } => ((x - min) / (max - min)).clamp(0.0, 1.0),
            Law::Normal { mean, sd } => normal((x - mean) / sd),
            Law::LogNormal { median, sigma } if x > 0.0 => normal(libm::log(x / median) / sigma),
            Law::LogNormal { .. } => 0.0,
            Law::Table(t) => t.number_cdf(2.0 * x),
            Law::Discrete { radii, cumulative } => {
                // The atoms within the truncation, up to `x` (an atom may
                // sit on either end).
                let weight = |k: usize| cumulative[k] - if k > 0 { cumulative[k - 1] } else { 0.0 };
                (0..radii.len())
                    .filter(|&k| radii[k] >= p.lo && radii[k] <= x.min(p.hi))
                    .map(weight)
                    .sum()
            }
        };
        if r < p.lo {
            return 0.0;
        }
        if r >= p.hi {
            return 1.0;
        }
        match &p.law {
            Law::Discrete { .. } => law(r) / law(p.hi),
            _ => (law(r) - law(p.lo)) / (law(p.hi) - law(p.lo)),
        }
    }

    /// Number-weighted mean sphere volume.
    pub fn mean_volume(&self) -> f64 {
        match self {
            SizeDistribution::Mono(r) => volume(*r),
            SizeDistribution::Poly(p) => p.mean_volume,
        }
    }

    /// The mean of `f(r)` over a fixed stream of draws (the same on every
    /// rank and every run): the estimate of the moments with no closed form.
    pub fn fixed_sample_mean(&self, f: impl Fn(f64) -> f64) -> f64 {
        self.fixed_sample().map(f).sum::<f64>() / MOMENT_DRAWS as f64
    }

    /// The share of the fixed stream's draws in each of `bins` bins
    /// (`bin(r)`, clamped to the last).
    pub fn fixed_sample_shares(&self, bins: usize, bin: impl Fn(f64) -> usize) -> Vec<f64> {
        let mut counts = vec![0u64; bins.max(1)];
        for r in self.fixed_sample() {
            counts[bin(r).min(bins.max(1) - 1)] += 1;
        }
        counts
            .iter()
            .map(|&c| c as f64 / MOMENT_DRAWS as f64)
            .collect()
    }

    /// The fixed stream of draws (the same on every rank and every run).
    fn fixed_sample(&self) -> impl Iterator<Item = f64> + '_ {
        let mut stream = CellStream::new(0, crate::rng::salt::INSERT, u64::MAX);
        (0..MOMENT_DRAWS).map(move |_| self.sample(&mut stream))
    }

    /// The spread of the sphere volumes, `sqrt(E[v²]) / E[v]`: 1 for one
    /// radius, about 5 for `lognormal:M,0.6`. The standard deviation of the
    /// volume of a Poisson number of draws of mean `n` is `spread E[v] sqrt(n)`.
    pub fn volume_spread(&self) -> f64 {
        match self {
            SizeDistribution::Mono(_) => 1.0,
            SizeDistribution::Poly(_) => {
                let second = self.fixed_sample_mean(|r| volume(r) * volume(r));
                second.sqrt() / self.fixed_sample_mean(volume)
            }
        }
    }

    /// True when every radius is equal.
    pub fn is_mono(&self) -> bool {
        matches!(self, SizeDistribution::Mono(_))
    }

    /// Draws one radius from `stream` (rejection within the truncation).
    pub fn sample(&self, stream: &mut CellStream) -> f64 {
        match self {
            SizeDistribution::Mono(r) => *r,
            SizeDistribution::Poly(p) => loop {
                let r = match &p.law {
                    Law::Uniform { min, max } => min + (max - min) * stream.uniform(),
                    Law::Normal { mean, sd } => mean + sd * stream.normal(),
                    Law::LogNormal { median, sigma } => median * libm::exp(sigma * stream.normal()),
                    Law::Discrete { radii, cumulative } => {
                        let u = stream.uniform();
                        let k = cumulative.partition_point(|c| *c <= u).min(radii.len() - 1);
                        radii[k]
                    }
                    Law::Table(t) => 0.5 * t.sample_diameter(stream),
                };
                if r >= p.lo && r <= p.hi {
                    return r;
                }
            },
        }
    }

    /// The spec as a user writes it (for the resolved scene).
    pub fn spec(&self) -> String {
        match self {
            SizeDistribution::Mono(r) => format!("mono:{r}"),
            SizeDistribution::Poly(p) => match &p.law {
                Law::Uniform { min, max } => format!("uniform:{min},{max}"),
                Law::Normal { mean, sd } => format!("normal:{mean},{sd}"),
                Law::LogNormal { median, sigma } => format!("lognormal:{median},{sigma}"),
                Law::Discrete { radii, cumulative } => {
                    let mut prev = 0.0;
                    let items: Vec<String> = radii
                        .iter()
                        .zip(cumulative)
                        .map(|(r, c)| {
                            let w = c - prev;
                            prev = *c;
                            format!("{r}@{w}")
                        })
                        .collect();
                    format!("discrete:{}", items.join(","))
                }
                Law::Table(t) => t.spec(),
            },
        }
    }
}

fn density(law: &Law, r: f64) -> f64 {
    match law {
        Law::Uniform { min, max } => {
            if max > min {
                1.0 / (max - min)
            } else {
                1.0
            }
        }
        Law::Normal { mean, sd } => {
            libm::exp(-((r - mean) * (r - mean)) / (2.0 * sd * sd)) / (sd * (2.0 * PI).sqrt())
        }
        Law::LogNormal { median, sigma } => {
            let z = libm::log(r / median) / sigma;
            libm::exp(-0.5 * z * z) / (r * sigma * (2.0 * PI).sqrt())
        }
        Law::Discrete { .. } | Law::Table(_) => {
            unreachable!("discrete laws are summed and tables closed-form, not integrated")
        }
    }
}

/// Probability mass of `[lo, hi]` and the mean volume within it (Simpson's rule).
fn integrate(law: &Law, lo: f64, hi: f64) -> (f64, f64) {
    if let Law::Uniform { min, max } = law {
        if max <= min {
            return (1.0, volume(*min));
        }
        let mass = (hi - lo) / (max - min);
        let mean_r3 =
            (hi * hi * (hi * hi) - lo * lo * (lo * lo)) / (4.0 * (hi - lo).max(f64::MIN_POSITIVE));
        return (
            mass,
            4.0 / 3.0 * PI * if hi > lo { mean_r3 } else { lo * lo * lo },
        );
    }
    let steps = 4096;
    let h = (hi - lo) / steps as f64;
    if h <= 0.0 {
        return (1.0, volume(lo));
    }
    let (mut mass, mut vol) = (0.0, 0.0);
    for k in 0..=steps {
        let r = lo + h * k as f64;
        let w = if k == 0 || k == steps {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let f = density(law, r);
        mass += w * f;
        vol += w * f * volume(r);
    }
    mass *= h / 3.0;
    vol *= h / 3.0;
    (mass, if mass > 0.0 { vol / mass } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_law_and_rejects_bad_ones() {
        assert!(SizeDistribution::parse("uniform:0.5,1.5", None).is_ok());
        assert!(SizeDistribution::parse("normal:1,0.1", None).is_ok());
        assert!(SizeDistribution::parse("lognormal:1,0.2", None).is_ok());
        assert!(SizeDistribution::parse("discrete:1@0.5,2@0.5", None).is_ok());
        for bad in [
            "uniform:1",
            "uniform:2,1",
            "uniform:-1,1",
            "normal:-10,1",
            "gamma:1,2",
            "discrete:1@0",
            "lognormal:0,1",
            "normal:1,0",
        ] {
            assert!(
                SizeDistribution::parse(bad, None).is_err(),
                "{bad} accepted"
            );
        }
        assert!(SizeDistribution::parse("uniform:1,2", Some([3.0, 4.0])).is_err());
    }

    #[test]
    fn samples_stay_in_support_and_match_mean_volume() {
        let d = SizeDistribution::parse("normal:1,0.2", None).unwrap();
        let mut s = CellStream::new(5, 5, 5);
        let n = 100_000;
        let mut vsum = 0.0;
        for _ in 0..n {
            let r = d.sample(&mut s);
            assert!(r >= d.r_min() && r <= d.r_max());
            vsum += volume(r);
        }
        let mean = vsum / n as f64;
        assert!(
            (mean / d.mean_volume() - 1.0).abs() < 0.01,
            "{mean} vs {}",
            d.mean_volume()
        );
    }

    #[test]
    fn uniform_mean_volume_is_exact() {
        let d = SizeDistribution::parse("uniform:1,2", None).unwrap();
        let expect = 4.0 / 3.0 * PI * (16.0 - 1.0) / 4.0;
        assert!((d.mean_volume() - expect).abs() < 1e-12);
    }

    /// The truncated law's CDF against the share of the fixed stream's
    /// draws at or below each radius (200 000 draws: within 0.005), for
    /// every law and a clip that cuts a discrete atom.
    #[test]
    fn cdf_is_the_share_of_draws_below() {
        for (spec, clip) in [
            ("uniform:0.5,1.5", None),
            ("normal:1,0.2", None),
            ("lognormal:1,0.3", None),
            ("normal:1,0.2", Some([0.9, 1.4])),
            ("discrete:0.5@0.2,1@0.3,2@0.5", None),
            ("discrete:0.5@0.2,1@0.3,2@0.5", Some([0.75, 2.0])),
        ] {
            let d = SizeDistribution::parse(spec, clip).unwrap();
            assert_eq!(d.cdf(d.r_min() * 0.999), 0.0, "{spec}");
            assert_eq!(d.cdf(d.r_max()), 1.0, "{spec}");
            let mut last = 0.0;
            for k in 0..=40 {
                let r = d.r_min() + (d.r_max() - d.r_min()) * k as f64 / 40.0;
                let share = d.fixed_sample_mean(|x| (x <= r) as u8 as f64);
                assert!(
                    (d.cdf(r) - share).abs() < 0.005,
                    "{spec} {clip:?} at {r}: {} against {share}",
                    d.cdf(r)
                );
                assert!(d.cdf(r) >= last, "{spec}: not monotonic at {r}");
                last = d.cdf(r);
            }
        }
    }
}
