//! NumPy's default random stream, bit for bit: `SeedSequence` feeding `PCG64`, read through
//! `Generator.random` / `Generator.uniform`.
//!
//! Gymnasium seeds every environment with `np.random.Generator(np.random.PCG64(SeedSequence(seed)))`,
//! so reproducing that stream gives the same initial states for the same seed as Gymnasium.
//!
//! ```
//! use envs::rng::NumpyRng;
//! let mut rng = NumpyRng::from_seed(0);
//! let u = rng.uniform(-1.0, 1.0);
//! assert!((-1.0..1.0).contains(&u));
//! ```

// SeedSequence constants (numpy/random/bit_generator.pyx, after Melissa O'Neill's seed_seq).
const INIT_A: u32 = 0x43b0_d7e5;
const MULT_A: u32 = 0x931e_8875;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;
const POOL_SIZE: usize = 4;

// PCG64 (XSL-RR 128/64) multiplier, numpy/random/src/pcg64/pcg64.h.
const PCG_MULT: u128 = (2_549_297_995_355_413_924_u128 << 64) | 4_865_540_595_714_422_341_u128;

/// The random stream of `np.random.default_rng(seed)`.
///
/// ```
/// use envs::rng::NumpyRng;
/// let mut a = NumpyRng::from_seed(42);
/// let mut b = NumpyRng::from_seed(42);
/// assert_eq!(a.next_u64(), b.next_u64());
/// ```
#[derive(Clone, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NumpyRng {
    state: u128,
    inc: u128,
}

fn hashmix(value: u32, hash_const: &mut u32) -> u32 {
    let mut value = value ^ *hash_const;
    *hash_const = hash_const.wrapping_mul(MULT_A);
    value = value.wrapping_mul(*hash_const);
    value ^ (value >> XSHIFT)
}

fn mix(x: u32, y: u32) -> u32 {
    let result = MIX_MULT_L
        .wrapping_mul(x)
        .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
    result ^ (result >> XSHIFT)
}

/// The entropy pool of `SeedSequence(seed)` with no spawn key.
fn seed_sequence_pool(seed: u64) -> [u32; POOL_SIZE] {
    // A Python int becomes its little-endian 32-bit words; 0 is the single word [0].
    let words = [seed as u32, (seed >> 32) as u32];
    let entropy = if seed >> 32 == 0 {
        &words[..1]
    } else {
        &words[..]
    };
    let mut hash_const = INIT_A;
    let mut pool = [0u32; POOL_SIZE];
    for (i, slot) in pool.iter_mut().enumerate() {
        *slot = hashmix(entropy.get(i).copied().unwrap_or(0), &mut hash_const);
    }
    for i_src in 0..POOL_SIZE {
        for i_dst in 0..POOL_SIZE {
            if i_src != i_dst {
                pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src], &mut hash_const));
            }
        }
    }
    // Entropy never exceeds the pool here (at most two words), so no words remain to mix in.
    pool
}

/// `SeedSequence.generate_state(4, np.uint64)`.
fn generate_state(pool: &[u32; POOL_SIZE]) -> [u64; 4] {
    let mut hash_const = INIT_B;
    let mut words = [0u32; 8];
    for (i, word) in words.iter_mut().enumerate() {
        let mut v = pool[i % POOL_SIZE] ^ hash_const;
        hash_const = hash_const.wrapping_mul(MULT_B);
        v = v.wrapping_mul(hash_const);
        *word = v ^ (v >> XSHIFT);
    }
    let mut out = [0u64; 4];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u64::from(words[2 * i]) | (u64::from(words[2 * i + 1]) << 32);
    }
    out
}

impl NumpyRng {
    /// The stream of `np.random.default_rng(seed)` (and of a Gymnasium env after `reset(seed=seed)`).
    ///
    /// ```
    /// use envs::rng::NumpyRng;
    /// // np.random.default_rng(0).random() == 0.6369616873214543
    /// assert_eq!(NumpyRng::from_seed(0).random(), 0.6369616873214543);
    /// ```
    pub fn from_seed(seed: u64) -> Self {
        let s = generate_state(&seed_sequence_pool(seed));
        let initstate = (u128::from(s[0]) << 64) | u128::from(s[1]);
        let initseq = (u128::from(s[2]) << 64) | u128::from(s[3]);
        let mut rng = NumpyRng {
            state: 0,
            inc: (initseq << 1) | 1,
        };
        rng.step();
        rng.state = rng.state.wrapping_add(initstate);
        rng.step();
        rng
    }

    fn step(&mut self) {
        self.state = self.state.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
    }

    /// The next raw 64-bit output (`PCG64.random_raw()`).
    ///
    /// ```
    /// use envs::rng::NumpyRng;
    /// let mut rng = NumpyRng::from_seed(7);
    /// assert_ne!(rng.next_u64(), rng.next_u64());
    /// ```
    pub fn next_u64(&mut self) -> u64 {
        self.step();
        let hi = (self.state >> 64) as u64;
        let lo = self.state as u64;
        (hi ^ lo).rotate_right((self.state >> 122) as u32)
    }

    /// A double in `[0, 1)` with 53 random bits (`Generator.random()`).
    ///
    /// ```
    /// use envs::rng::NumpyRng;
    /// let x = NumpyRng::from_seed(1).random();
    /// assert!((0.0..1.0).contains(&x));
    /// ```
    pub fn random(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// `Generator.uniform(low, high)`: `low + (high - low) * random()`.
    ///
    /// ```
    /// use envs::rng::NumpyRng;
    /// let x = NumpyRng::from_seed(3).uniform(-0.6, -0.4);
    /// assert!((-0.6..-0.4).contains(&x));
    /// ```
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.random()
    }

    /// A standard normal draw by the Box-Muller transform.
    ///
    /// This is NumPy's distribution but not its stream (NumPy uses a ziggurat); the DeepMind
    /// Control Suite tasks that use it are not reproduced bit for bit anyway (they run MuJoCo).
    ///
    /// ```
    /// use envs::rng::NumpyRng;
    /// let z = NumpyRng::from_seed(5).standard_normal();
    /// assert!(z.is_finite());
    /// ```
    pub fn standard_normal(&mut self) -> f64 {
        // 1 - random() lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.random();
        let u2 = self.random();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(core::f64::consts::TAU * u2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Printed by NumPy 2.x: `np.random.PCG64(s).random_raw(3)` and `default_rng(s).random()`.
    #[test]
    fn matches_numpy_raw_stream() {
        let mut rng = NumpyRng::from_seed(0);
        assert_eq!(
            [rng.next_u64(), rng.next_u64(), rng.next_u64()],
            NUMPY_RAW_SEED0
        );
        let mut rng = NumpyRng::from_seed(1 << 40);
        assert_eq!(rng.next_u64(), NUMPY_RAW_SEED_2_POW_40);
    }

    const NUMPY_RAW_SEED0: [u64; 3] = [
        11_749_869_230_777_074_271,
        4_976_686_463_289_251_617,
        755_828_109_848_996_024,
    ];
    const NUMPY_RAW_SEED_2_POW_40: u64 = 6_655_761_860_222_389_633;
}
