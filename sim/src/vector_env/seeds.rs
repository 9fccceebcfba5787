//! The episode seeds of each sub-environment: `reset(seed)` starts a sub-environment's
//! sequence, and every later episode of it (a reset without a seed, or an autoreset) takes
//! the next seed of that sequence, so a whole run replays from the seeds given to `reset`.

/// SplitMix64's finaliser: a fixed bijection that scatters nearby integers.
pub fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One sub-environment's seed sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedSequence {
    base: u64,
    episode: u64,
}

impl SeedSequence {
    /// A sequence whose first episode has seed `base`.
    pub fn new(base: u64) -> Self {
        Self { base, episode: 0 }
    }

    /// The current episode's seed: `base` itself for the first episode (so
    /// `reset(seed=s)` flies exactly the episode `aviary episode --seed s` flies), then
    /// seeds below 2^53.
    pub fn current(&self) -> u64 {
        if self.episode == 0 {
            self.base
        } else {
            // 53 bits: a seed survives JSON readers that parse numbers as doubles (the web UI)
            // and numpy's int64.
            mix(self.base ^ mix(self.episode)) >> 11
        }
    }

    /// Moves to the next episode and returns its seed.
    pub fn advance(&mut self) -> u64 {
        self.episode += 1;
        self.current()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_replay_and_differ() {
        let mut a = SeedSequence::new(5);
        let mut b = SeedSequence::new(5);
        assert_eq!(a.current(), 5);
        let sa: Vec<u64> = (0..4).map(|_| a.advance()).collect();
        let sb: Vec<u64> = (0..4).map(|_| b.advance()).collect();
        assert_eq!(sa, sb);
        let mut c = SeedSequence::new(6);
        let sc: Vec<u64> = (0..4).map(|_| c.advance()).collect();
        assert!(sa.iter().all(|s| !sc.contains(s)));
        assert!(sa.iter().chain(&sc).all(|&s| s < 1 << 53));
    }
}
