//! The d10, d50 and d90 by mass and by number of the spheres a run wrote,
//! and the mean and spread of their diameters, exact and the same on any
//! number of ranks.
//!
//! `d_q` by mass is the smallest written diameter `d` such that the spheres
//! of diameter at most `d` hold at least the fraction `q` of the total mass
//! (volume; one density); by number, at least the fraction `q` of the
//! spheres. Each sphere's mass is the fixed-point integer
//! `floor((r / r_max)³ 2⁶⁴)` (by number, 1), so sums are exact integers
//! whatever the order or the split over ranks, and the comparison
//! `100 m(≤ d) ≥ 100 q M` is exact. Each rank sorts its radii once and keeps block prefix sums; the
//! answer is found by bisection over the bit patterns of positive `f64`
//! (ordered like the values), one global sum per step: at most 64 steps per
//! quantile, and the answer is always one of the written radii.

use rayon::slice::ParallelSliceMut;

use crate::comm::Comm;
use crate::psd::Basis;

/// The quantiles the summary prints, in percent of the mass.
pub const SUMMARY_PERCENTS: [u32; 3] = [10, 50, 90];

/// Sorted radii per block of prefix sums.
const BLOCK: usize = 4096;
/// 2^64 as a float: the fixed-point unit of a mass.
const FIXED_ONE: f64 = 18_446_744_073_709_551_616.0;

/// One rank's radii, sorted, with their fixed-point masses (or counts)
/// summed per block.
struct Sorted {
    radii: Vec<f64>,
    /// `prefix[k]`: mass of `radii[..k * BLOCK]`.
    prefix: Vec<u128>,
    scale: f64,
    basis: Basis,
}

impl Sorted {
    fn new(radii: &[f64], r_max: f64, basis: Basis) -> Self {
        let mut radii = radii.to_vec();
        radii.par_sort_unstable_by(f64::total_cmp);
        let scale = 1.0 / r_max;
        let mut this = Sorted {
            radii,
            prefix: vec![0],
            scale,
            basis,
        };
        let mut acc = 0u128;
        for block in this.radii.chunks(BLOCK) {
            acc += block.iter().map(|&r| this.mass(r)).sum::<u128>();
            this.prefix.push(acc);
        }
        this
    }

    /// The weight of one sphere: its fixed-point mass, or 1 by number.
    #[inline]
    fn mass(&self, r: f64) -> u128 {
        match self.basis {
            Basis::Mass => {
                let s = r * self.scale;
                (s * s * s * FIXED_ONE) as u128
            }
            Basis::Number => 1,
        }
    }

    /// Mass of the radii `<= x`.
    fn mass_at_most(&self, x: f64) -> u128 {
        let j = self.radii.partition_point(|&r| r <= x);
        let block = j / BLOCK;
        self.prefix[block]
            + self.radii[block * BLOCK..j]
                .iter()
                .map(|&r| self.mass(r))
                .sum::<u128>()
    }

    fn total(&self) -> u128 {
        *self.prefix.last().unwrap_or(&0)
    }
}

/// The d10, d50 and d90 (diameters) of a packing by mass and by number,
/// and the mean and standard deviation of its diameters by number: what
/// the summary prints and the file's attributes hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Passing {
    pub mass: [f64; 3],
    pub number: [f64; 3],
    /// Mean and standard deviation of the diameters (by number).
    pub mean_sd: [f64; 2],
}

/// The three lines the summary and `packgen report` print, each after
/// `indent`.
pub fn passing_text(p: &Passing, indent: &str) -> String {
    let quantiles: String = [("mass  ", p.mass), ("number", p.number)]
        .iter()
        .map(|(what, d)| {
            format!(
                "{indent}d10 d50 d90 {what} {:.6} {:.6} {:.6} (diameters)\n",
                d[0], d[1], d[2]
            )
        })
        .collect();
    let [mean, sd] = p.mean_sd;
    quantiles + &format!("{indent}diameter mean sd   {mean:.6} {sd:.6} (by number)\n")
}

/// Mean and standard deviation of the diameters of every rank's spheres
/// (`radii`: this rank's own; `hi` the largest of all), from exact sums:
/// each sphere adds `floor((r / hi) 2^64)` and `floor((r / hi)^2 2^64)`, so
/// the result is the same bits on any split. Collective.
fn mean_sd(radii: &[f64], hi: f64, comm: &dyn Comm) -> [f64; 2] {
    let fixed = |x: f64| (x * FIXED_ONE) as u128;
    let (s1, s2) = radii.iter().fold((0u128, 0u128), |(a, b), &r| {
        let x = r / hi;
        (a + fixed(x), b + fixed(x * x))
    });
    let n = comm.sum_u64(radii.len() as u64) as f64;
    let (s1, s2) = (comm.sum_u128(s1) as f64, comm.sum_u128(s2) as f64);
    let mean = s1 / FIXED_ONE / n;
    let var = (s2 / FIXED_ONE / n - mean * mean).max(0.0);
    [2.0 * hi * mean, 2.0 * hi * var.sqrt()]
}

/// [`SUMMARY_PERCENTS`] of the spheres of every rank (`radii`: this rank's
/// own) by mass and by number; `None` when there are no spheres or every
/// radius is the same. Collective: every rank calls it.
pub fn summary_passing(radii: &[f64], comm: &dyn Comm) -> Option<Passing> {
    let of = |basis| {
        passing_diameters(radii, basis, comm, &SUMMARY_PERCENTS).map(|d| [d[0], d[1], d[2]])
    };
    let mass = of(Basis::Mass)?;
    let number = of(Basis::Number)?;
    let hi = comm.max_f64(radii.iter().copied().fold(0.0, f64::max));
    Some(Passing {
        mass,
        number,
        mean_sd: mean_sd(radii, hi, comm),
    })
}

/// The diameters that `percents` of the mass (or of the number, by
/// `basis`) pass, over the radii of every rank (`radii`: this rank's own
/// spheres). `None` when there are no spheres or every radius is the same.
/// Collective: every rank calls it.
pub fn passing_diameters(
    radii: &[f64],
    basis: Basis,
    comm: &dyn Comm,
    percents: &[u32],
) -> Option<Vec<f64>> {
    let lo = radii.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = radii.iter().copied().fold(0.0, f64::max);
    let (lo, hi) = (comm.min_f64(lo), comm.max_f64(hi));
    if !(lo.is_finite() && hi > lo && lo > 0.0) {
        return None;
    }
    let sorted = Sorted::new(radii, hi, basis);
    let total = comm.sum_u128(sorted.total());
    let answers = percents
        .iter()
        .map(|&q| {
            let need = u128::from(q.min(100)) * total;
            let (mut a, mut b) = (lo.to_bits(), hi.to_bits());
            while a < b {
                let mid = a + (b - a) / 2;
                let passing = comm.sum_u128(sorted.mass_at_most(f64::from_bits(mid)));
                if 100 * passing >= need {
                    b = mid;
                } else {
                    a = mid + 1;
                }
            }
            2.0 * f64::from_bits(a)
        })
        .collect();
    Some(answers)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::Local;

    /// A brute-force reference: sort, accumulate r³ in f64, first diameter at or over q.
    fn reference(radii: &[f64], q: f64) -> f64 {
        let mut v = radii.to_vec();
        v.sort_by(f64::total_cmp);
        let total: f64 = v.iter().map(|r| r * r * r).sum();
        let mut acc = 0.0;
        for r in &v {
            acc += r * r * r;
            if acc >= q * total * (1.0 - 1e-12) {
                return 2.0 * r;
            }
        }
        2.0 * v[v.len() - 1]
    }

    #[test]
    fn quantiles_match_a_sorted_sum_and_are_written_radii() {
        let mut stream = crate::rng::CellStream::new(3, 1, 4);
        let radii: Vec<f64> = (0..3 * BLOCK + 17)
            .map(|_| 0.2 + stream.uniform())
            .collect();
        let got = passing_diameters(&radii, Basis::Mass, &Local, &SUMMARY_PERCENTS).unwrap();
        for (d, q) in got.iter().zip([0.1, 0.5, 0.9]) {
            assert_eq!(*d, reference(&radii, q), "q = {q}");
            assert!(radii.contains(&(d / 2.0)));
        }
        assert!(got[0] < got[1] && got[1] < got[2]);
    }

    #[test]
    fn two_sizes_by_hand() {
        // 9 small spheres (r = 1) and 1 large (r = 2): masses 9 and 8, so
        // the small ones hold 9/17 = 52.9 % of the mass.
        let mut radii = vec![1.0; 9];
        radii.push(2.0);
        let got = passing_diameters(&radii, Basis::Mass, &Local, &[10, 50, 52, 53, 90, 100]);
        assert_eq!(got.unwrap(), vec![2.0, 2.0, 2.0, 4.0, 4.0, 4.0]);
        // By number the small ones are 90 % of the spheres.
        let got = passing_diameters(&radii, Basis::Number, &Local, &[10, 50, 90, 91, 100]);
        assert_eq!(got.unwrap(), vec![2.0, 2.0, 2.0, 4.0, 4.0]);
        let p = summary_passing(&radii, &Local).unwrap();
        assert_eq!((p.mass, p.number), ([2.0, 2.0, 4.0], [2.0, 2.0, 2.0]));
        // Diameters nine of 2 and one of 4: mean 2.2, sd 0.6.
        let [mean, sd] = p.mean_sd;
        assert!(
            (mean - 2.2).abs() < 1e-12 && (sd - 0.6).abs() < 1e-12,
            "{mean} {sd}"
        );
        assert_eq!(summary_passing(&[1.5; 4], &Local), None);
        assert_eq!(summary_passing(&[], &Local), None);
    }

    /// By number: the smallest written diameter with at least q N spheres
    /// at or below it (the sorted radius of rank ceil(q N)).
    #[test]
    fn number_quantiles_are_order_statistics() {
        let mut stream = crate::rng::CellStream::new(5, 1, 4);
        let radii: Vec<f64> = (0..2 * BLOCK + 5).map(|_| 0.1 + stream.uniform()).collect();
        let mut sorted = radii.clone();
        sorted.sort_by(f64::total_cmp);
        let got = passing_diameters(&radii, Basis::Number, &Local, &SUMMARY_PERCENTS).unwrap();
        for (d, q) in got.iter().zip([10, 50, 90]) {
            let rank = (q * radii.len()).div_ceil(100);
            assert_eq!(*d, 2.0 * sorted[rank - 1], "q = {q}");
        }
    }

    /// The mean and spread agree with plain sums, and are the same bits
    /// whichever order the spheres come in (the sums are exact).
    #[test]
    fn mean_and_sd_are_exact_sums() {
        let mut stream = crate::rng::CellStream::new(7, 1, 2);
        let radii: Vec<f64> = (0..10_001).map(|_| 0.2 + stream.uniform()).collect();
        let n = radii.len() as f64;
        let mean = radii.iter().map(|r| 2.0 * r).sum::<f64>() / n;
        let var = radii.iter().map(|r| (2.0 * r - mean).powi(2)).sum::<f64>() / n;
        let got = summary_passing(&radii, &Local).unwrap().mean_sd;
        assert!((got[0] - mean).abs() < 1e-12, "{got:?} against {mean}");
        assert!(
            (got[1] - var.sqrt()).abs() < 1e-9,
            "{got:?} against {}",
            var.sqrt()
        );
        let mut reversed = radii.clone();
        reversed.reverse();
        assert_eq!(summary_passing(&reversed, &Local).unwrap().mean_sd, got);
    }
}
