//! Deterministic xorshift stream in `[-1, 1)`, so a failing case
//! reproduces from its seed. Included by path (`#[path = ...] mod
//! xorshift;`) from the active-set tests.

/// xorshift64 state.
pub struct Gen(pub u64);

impl Gen {
    /// Next value in `[-1, 1)`.
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}
