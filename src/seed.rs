//! Seed derivation: every episode's randomness comes from (run seed, scenario, episode index),
//! split into independent named streams, so results do not depend on threads or processes.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Independent random streams of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Initial scene, appearances, behaviour noise.
    World = 1,
    /// Sensor noise, false detections.
    Sensor = 2,
    /// Randomised policies.
    Policy = 3,
    /// Randomised belief updaters (the particle filter).
    Belief = 4,
}

pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a, stable across platforms and Rust versions (unlike `DefaultHasher`).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

/// The seed of one episode.
pub fn episode_seed(run_seed: u64, scenario: &str, episode: u64) -> u64 {
    splitmix64(splitmix64(run_seed ^ fnv1a(scenario.as_bytes())).wrapping_add(episode))
}

/// A generator for one stream of an episode.
pub fn rng(seed: u64, stream: Stream) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream as u64);
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn seeds_differ_by_every_component() {
        let base = episode_seed(1, "a", 0);
        assert_ne!(base, episode_seed(2, "a", 0));
        assert_ne!(base, episode_seed(1, "b", 0));
        assert_ne!(base, episode_seed(1, "a", 1));
        assert_eq!(base, episode_seed(1, "a", 0));
    }

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a: u64 = rng(7, Stream::World).random();
        let b: u64 = rng(7, Stream::Sensor).random();
        assert_ne!(a, b);
        assert_eq!(a, rng(7, Stream::World).random::<u64>());
    }
}
