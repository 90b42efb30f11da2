//! The model's own random streams: SplitMix64 (Steele, Lea and Flood 2014).
//! Small, fast, and the same on every platform, so a seed names one outcome.

mod ziggurat;

/// A SplitMix64 generator.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// The generator seeded with `seed`.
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

/// `uniform_hash` part-way: the state after some of its words. Draws that
/// share their first words (a vehicle's noise at every step) compute them
/// once; the result is the same as hashing all the words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HashPrefix(u64);

impl HashPrefix {
    /// The state before any word.
    pub fn new(seed: u64) -> HashPrefix {
        HashPrefix(mix(seed ^ 0x5851_F42D_4C95_7F2D))
    }

    /// The state after one more word.
    #[inline]
    pub fn push(self, word: u64) -> HashPrefix {
        HashPrefix(mix(self.0.wrapping_add(0x9E37_79B9_7F4A_7C15) ^ word))
    }

    /// The uniform draw in [0, 1) of the words so far.
    #[inline]
    pub fn unit(self) -> f64 {
        unit(self.0)
    }

    /// The 64 bits of the words so far.
    #[inline]
    fn bits(self) -> u64 {
        self.0
    }

    /// The standard normal draw of `normal_hash` with these words: the
    /// ziggurat, attempt `a` drawing from the words followed by `a`.
    #[inline]
    pub fn normal(self) -> f64 {
        ziggurat::normal(|attempt| self.push(attempt))
    }
}

/// A uniform draw in [0, 1) that is a pure function of its arguments, for
/// draws that must agree wherever they are made (message loss, docs/model.md section 10).
pub fn uniform_hash(seed: u64, words: &[u64]) -> f64 {
    words
        .iter()
        .fold(HashPrefix::new(seed), |prefix, &w| prefix.push(w))
        .unit()
}

/// A standard normal draw that is a pure function of its arguments: the
/// ziggurat of Marsaglia and Tsang with 256 layers, its attempt `a` taking
/// its bits from the [`uniform_hash`] state of `words` followed by `a`
/// (docs/model.md section 10.7). Nearly every draw is one hash and one
/// multiplication, the same on every platform; the rare wedge and tail
/// draws call the platform's `exp` and `ln`, as Box-Muller called `ln` and
/// `cos` at every draw.
pub fn normal_hash(seed: u64, words: [u64; 3]) -> f64 {
    words
        .iter()
        .fold(HashPrefix::new(seed), |prefix, &w| prefix.push(w))
        .normal()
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

    #[test]
    fn a_normal_draw_inside_its_layer_is_its_point_scaled_to_the_layer() {
        // Attempt 0 of the words [1, 2, k]: the layer is the low 8 bits, the
        // point 2u - 1 in [-1, 1); inside the layer's rectangle, that is the
        // draw.
        let inside = (0..100u64)
            .filter_map(|k| {
                let draw = HashPrefix::new(7).push(1).push(2).push(k).push(0);
                let layer = (draw.bits() & 0xFF) as usize;
                let x = (2.0 * uniform_hash(7, &[1, 2, k, 0]) - 1.0) * ziggurat::X[layer];
                (x.abs() < ziggurat::X[layer + 1]).then_some((k, x))
            })
            .collect::<Vec<_>>();
        assert!(inside.len() > 90, "{}", inside.len());
        for (k, x) in inside {
            assert_eq!(normal_hash(7, [1, 2, k]).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn normal_draws_of_each_path_keep_their_bits() {
        // Draws through the fast path, an accepted wedge, a rejected wedge
        // and the tail, computed by a separate implementation (Python, the
        // same tables and glibc's exp and ln): a change to any path, its
        // words or its order changes one of them.
        for (k, bits) in [
            (0, 0x3FE6_EB25_ED7A_AA55u64),
            (35, 0xBFF7_CF78_105A_2B3E),
            (321, 0x3FF1_1130_E31C_0C0A),
            (445, 0x400E_11D3_1E86_13CC),
        ] {
            let z = normal_hash(1, [9, 4, k]);
            assert_eq!(z.to_bits(), bits, "draw {k}: {z}");
        }
    }

    #[test]
    fn normal_draws_are_standard_normal_into_the_tails() {
        // 1 000 000 draws: mean 0 and variance 1 within 5 standard errors,
        // and the share beyond 1, 2, 3, the ziggurat's tail edge R and 4
        // standard deviations within 5 binomial standard errors of
        // erfc(x / sqrt 2) (mpmath, 15 digits).
        let n = 1_000_000u64;
        let draws: Vec<f64> = (0..n).map(|k| normal_hash(1, [9, 4, k])).collect();
        let mean = draws.iter().sum::<f64>() / n as f64;
        let variance = draws.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n as f64;
        let se = 1.0 / (n as f64).sqrt();
        assert!(mean.abs() < 5.0 * se, "mean {mean}");
        assert!(
            (variance - 1.0).abs() < 5.0 * se * 2f64.sqrt(),
            "variance {variance}"
        );
        for (edge, share) in [
            (1.0, 0.317310507862914),
            (2.0, 0.0455002638963584),
            (3.0, 0.00269979606326019),
            (ziggurat::R, 0.000258032487653901),
            (4.0, 6.33424836662398e-5),
        ] {
            let beyond = draws.iter().filter(|z| z.abs() > edge).count() as f64;
            let expected = share * n as f64;
            let sd = (expected * (1.0 - share)).sqrt();
            assert!(
                (beyond - expected).abs() < 5.0 * sd,
                "beyond {edge}: {beyond}, expected {expected}"
            );
        }
        let positive = draws.iter().filter(|z| **z > 0.0).count() as f64;
        assert!((positive - 0.5 * n as f64).abs() < 5.0 * 0.5 * (n as f64).sqrt());
    }
}
