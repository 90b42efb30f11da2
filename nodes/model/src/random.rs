//! The model's own random streams: SplitMix64 (Steele, Lea and Flood 2014).
//! Small, fast, and the same on every platform, so a seed names one outcome.

/// A SplitMix64 generator.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.state)
    }

    /// A uniform draw in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        unit(self.next_u64())
    }
}

/// SplitMix64's finaliser: a bijection that scatters nearby inputs.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform draw in [0, 1) that is a pure function of its arguments, for
/// draws that must agree wherever they are made (message loss, docs/model.md section 10).
pub fn uniform_hash(seed: u64, words: &[u64]) -> f64 {
    let mut z = mix(seed ^ 0x5851_F42D_4C95_7F2D);
    for &w in words {
        z = mix(z.wrapping_add(0x9E37_79B9_7F4A_7C15) ^ w);
    }
    unit(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // Reference values of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        let mut rng = SplitMix64::new(0);
        assert_eq!(rng.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(rng.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(rng.next_u64(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn draws_are_in_the_unit_interval_and_hashes_are_pure() {
        let mut rng = SplitMix64::new(42);
        let mean = (0..100_000).map(|_| rng.next_f64()).sum::<f64>() / 100_000.0;
        assert!((mean - 0.5).abs() < 0.005, "{mean}");
        assert_eq!(uniform_hash(1, &[2, 3, 4]), uniform_hash(1, &[2, 3, 4]));
        assert_ne!(uniform_hash(1, &[2, 3, 4]), uniform_hash(1, &[3, 2, 4]));
        assert!((0.0..1.0).contains(&uniform_hash(9, &[u64::MAX])));
    }
}
