//! Deterministic per-task seeds.

/// SplitMix64 finaliser.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E3779B97F4A7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
    z ^ (z >> 31)
}

/// The seed of task `task` of a run seeded with `seed` (independent of workers and order).
pub fn task_seed(seed: u64, task: u64) -> u64 {
    mix64(mix64(seed) ^ task.wrapping_mul(0xD1B54A32D192ED03))
}

/// A nonzero 31-bit seed for OMPL's `RNG::setSeed` (which rejects 0).
pub fn ompl_seed(seed: u64) -> u32 {
    ((mix64(seed ^ 0x5EED) % 0x7FFF_FFFE) + 1) as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn seeds_differ_and_are_nonzero() {
        assert_ne!(task_seed(0, 0), task_seed(0, 1));
        assert_ne!(task_seed(0, 1), task_seed(1, 0));
        for s in 0..1000 {
            assert!(ompl_seed(s) > 0 && ompl_seed(s) < 0x7FFF_FFFF);
        }
    }
}
