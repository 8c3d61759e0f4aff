//! Random streams and hashes that make a run a pure function of
//! (scene, seed): one stream per global cell, and id-derived priorities.
//! Transcendental functions come from the pure-Rust `libm` crate, not the C
//! library, so the bits do not depend on the platform.

use rand_core::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The value in [0, 1) of the high 53 bits of a random word `h` (the
/// streams' and the hash draws' one conversion).
#[inline]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A test's stream of hashes: [`splitmix64`] applied again and again
/// from `seed` (each value the next one's input).
#[cfg(test)]
pub fn test_stream(seed: u64) -> impl FnMut() -> u64 {
    let mut state = seed;
    move || {
        state = splitmix64(state);
        state
    }
}

/// The splitmix64 finaliser: a bijective mix of 64 bits.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Mixes a seed with a key (a cell index, a particle id, a stage salt).
#[inline]
pub fn mix(seed: u64, key: u64) -> u64 {
    splitmix64(splitmix64(seed) ^ key.rotate_left(32) ^ 0xD1B5_4A32_D192_ED03)
}

/// Salts that keep the streams of different stages independent.
pub mod salt {
    pub const INSERT: u64 = 0x1;
    pub const PRIORITY: u64 = 0x2;
    pub const RANDOM_DELETE: u64 = 0x3;
    pub const REFILL: u64 = 0x4;
    /// Extra insertion rounds (`insert_round(k)` for round k >= 1).
    const INSERT_ROUND: u64 = 0x5;

    /// The salt of insertion round `round`: [`INSERT`] for the first
    /// (round 0), then one distinct salt per round, so the stream of a
    /// cell's extra draws is keyed by (seed, cell, round).
    pub const fn insert_round(round: u32) -> u64 {
        if round == 0 {
            INSERT
        } else {
            INSERT_ROUND | (round as u64) << 8
        }
    }
}

/// The random stream of one global cell for one stage.
pub struct CellStream {
    rng: Xoshiro256PlusPlus,
}

impl CellStream {
    /// The stream for `cell` in stage `salt` of run `seed`.
    pub fn new(seed: u64, salt: u64, cell: u64) -> Self {
        let s = mix(mix(seed, salt), cell);
        let mut bytes = [0u8; 32];
        for (k, chunk) in bytes.chunks_mut(8).enumerate() {
            chunk.copy_from_slice(&splitmix64(s.wrapping_add(k as u64)).to_le_bytes());
        }
        CellStream {
            rng: rand_core::SeedableRng::from_seed(bytes),
        }
    }

    /// A uniform `u64`.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    /// A uniform value in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// A uniform value in (0, 1], safe for logarithms.
    #[inline]
    pub fn uniform_open0(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal deviate (Box-Muller; one of the pair is dropped so
    /// that the stream has no hidden state).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform_open0();
        let v = self.uniform();
        (-2.0 * libm::log(u)).sqrt() * libm::cos(std::f64::consts::TAU * v)
    }

    /// A Poisson deviate of mean `lambda`. Large means are split into parts of
    /// at most 16, since a sum of Poisson variables is Poisson; the cost is
    /// proportional to the count drawn, which the caller generates anyway.
    pub fn poisson(&mut self, lambda: f64) -> u64 {
        let mut remaining = lambda;
        let mut count = 0;
        while remaining > 0.0 {
            let part = remaining.min(16.0);
            remaining -= part;
            let limit = libm::exp(-part);
            let mut product = self.uniform();
            while product > limit {
                count += 1;
                product *= self.uniform();
            }
        }
        count
    }
}

/// The visiting priority of a particle: a hash of its id, ties broken by the
/// id itself, so the order is total and independent of memory layout.
/// Smaller comes first.
#[inline]
pub fn priority(seed: u64, id: u64) -> (u64, u64) {
    Priorities::new(seed).of(id)
}

/// [`priority`] with the seed's half of the hash done once.
#[derive(Debug, Clone, Copy)]
pub struct Priorities {
    mixed_seed: u64,
}

impl Priorities {
    pub fn new(seed: u64) -> Self {
        Priorities {
            mixed_seed: splitmix64(seed ^ salt::PRIORITY),
        }
    }

    /// The priority of particle `id` (equal to `priority(seed, id)`).
    #[inline]
    pub fn of(&self, id: u64) -> (u64, u64) {
        (
            splitmix64(self.mixed_seed ^ id.rotate_left(32) ^ 0xD1B5_4A32_D192_ED03),
            id,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_cell_same_stream_other_seed_other_stream() {
        let draw = |seed, cell| {
            let mut s = CellStream::new(seed, salt::INSERT, cell);
            (0..8).map(|_| s.next_u64()).collect::<Vec<_>>()
        };
        assert_eq!(draw(7, 42), draw(7, 42));
        assert_ne!(draw(7, 42), draw(8, 42));
        assert_ne!(draw(7, 42), draw(7, 43));
    }

    #[test]
    fn insert_rounds_have_their_own_streams() {
        assert_eq!(salt::insert_round(0), salt::INSERT);
        let salts: Vec<u64> = (0..64).map(salt::insert_round).collect();
        for (k, a) in salts.iter().enumerate() {
            assert!(![salt::PRIORITY, salt::RANDOM_DELETE, salt::REFILL].contains(a));
            assert!(!salts[k + 1..].contains(a), "round {k}");
        }
    }

    #[test]
    fn priorities_match_the_plain_hash() {
        let p = Priorities::new(77);
        for id in [0, 1, 5 << 24, u64::MAX] {
            assert_eq!(p.of(id), (mix(77 ^ salt::PRIORITY, id), id));
        }
    }

    #[test]
    fn poisson_mean_and_variance() {
        let mut s = CellStream::new(1, 9, 9);
        for &lambda in &[0.5, 3.0, 40.0] {
            let n = 20_000;
            let xs: Vec<f64> = (0..n).map(|_| s.poisson(lambda) as f64).collect();
            let mean = xs.iter().sum::<f64>() / n as f64;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
            assert!(
                (mean - lambda).abs() < 0.05 * lambda + 0.02,
                "mean {mean} for {lambda}"
            );
            assert!(
                (var - lambda).abs() < 0.1 * lambda + 0.05,
                "var {var} for {lambda}"
            );
        }
    }

    #[test]
    fn uniform_in_unit_interval_and_normal_moments() {
        let mut s = CellStream::new(3, 1, 2);
        let n = 50_000;
        let mut sum = 0.0;
        let mut sq = 0.0;
        for _ in 0..n {
            let u = s.uniform();
            assert!((0.0..1.0).contains(&u));
            let z = s.normal();
            sum += z;
            sq += z * z;
        }
        assert!((sum / n as f64).abs() < 0.02);
        assert!((sq / n as f64 - 1.0).abs() < 0.03);
    }
}
