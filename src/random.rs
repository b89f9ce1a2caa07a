//! Seeded, counter-based random numbers: every value is a pure function of (seed, stream,
//! index), so a simulation gives the same bytes whatever the thread count or the order in
//! which pixels are visited.

/// SplitMix64's finaliser: a bijective mix of 64 bits (Steele, Lea and Flood 2014).
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The 64 random bits number `index` of stream `stream` under `seed`.
pub fn bits(seed: u64, stream: u64, index: u64) -> u64 {
    mix(mix(seed ^ mix(stream.wrapping_add(0x9e37_79b9_7f4a_7c15))).wrapping_add(index))
}

/// A uniform number in the open interval (0, 1).
pub fn uniform(seed: u64, stream: u64, index: u64) -> f64 {
    // 53 random bits, offset by half a step so neither 0 nor 1 occurs.
    ((bits(seed, stream, index) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// A standard normal number (Box–Muller on two uniforms of the same counter).
pub fn normal(seed: u64, stream: u64, index: u64) -> f64 {
    let u1 = uniform(seed, stream, 2 * index);
    let u2 = uniform(seed, stream, 2 * index + 1);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_have_unit_variance_and_are_reproducible() {
        let n = 200_000u64;
        let samples: Vec<f64> = (0..n).map(|i| normal(7, 3, i)).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "{mean} {var}"
        );
        assert_eq!(normal(7, 3, 12345), samples[12345]);
        assert_ne!(normal(8, 3, 12345), samples[12345]);
        assert!(
            (0..10_000).all(|i| (0.0..1.0).contains(&uniform(1, 2, i)) && uniform(1, 2, i) > 0.0)
        );
    }
}
