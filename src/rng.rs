//! The crate's one seeded pseudo-random generator: SplitMix64 (G. L. Steele, D. Lea, C. H. Flood, "Fast
//! splittable pseudorandom number generators", OOPSLA 2014). It draws the sensor noise of the detection
//! study (`detect`) and the random matrices of tests and benchmarks, so that every figure is
//! reproducible from its seed.

use crate::lti::Mat;

/// SplitMix64 state; `SplitMix(seed)` starts a sequence.
#[derive(Clone, Debug)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1] (never 0, so that its logarithm is finite).
    #[allow(clippy::cast_precision_loss)]
    pub fn unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [-1, 1).
    #[allow(clippy::cast_precision_loss)]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// Standard normal (Box–Muller, cosine branch).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.unit(), self.unit());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// An `r` x `c` matrix of [`SplitMix::uniform`] entries, drawn column by column.
    pub fn matrix(&mut self, r: usize, c: usize) -> Mat {
        Mat::from_fn(r, c, |_, _| self.uniform())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first outputs for seed 0 of the reference implementation (Vigna's splitmix64.c, as quoted
    /// in the test vectors of Java's `SplittableRandom` and Rust's `rand_xoshiro`):
    /// 0xe220a8397b1dcdaf, 0x6e789e6aa1b965f4, 0x06c45d188009454f.
    #[test]
    fn matches_the_reference_sequence() {
        let mut g = SplitMix(0);
        assert_eq!(g.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(g.next_u64(), 0x6e78_9e6a_a1b9_65f4);
        assert_eq!(g.next_u64(), 0x06c4_5d18_8009_454f);
    }

    #[test]
    fn ranges_and_moments() {
        let mut g = SplitMix(9);
        let n = 20_000;
        let (mut su, mut sn, mut sn2) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let u = g.uniform();
            assert!((-1.0..1.0).contains(&u));
            let w = g.unit();
            assert!(w > 0.0 && w <= 1.0);
            su += u;
            let z = g.normal();
            sn += z;
            sn2 += z * z;
        }
        let nf = f64::from(n);
        // Means within ~4 standard errors (1/sqrt(3 n) and 1/sqrt(n)), variance within 0.05.
        assert!((su / nf).abs() < 0.02);
        assert!((sn / nf).abs() < 0.03);
        assert!((sn2 / nf - 1.0).abs() < 0.05);
    }
}
