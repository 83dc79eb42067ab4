//! Any (config bytes, sample stream): the first two bytes say how long the config is; it gets
//! a valid CRC so that mutations reach the checks behind it; the rest is a stream of samples
//! (a presence byte, then the channels as f64). A typed error, or commands inside the
//! actuator's range, never a panic.
#![no_main]

use controller::Controller;
use libfuzzer_sys::fuzz_target;
use policy_core::format::{CRC_LEN, seal};

fuzz_target!(|data: &[u8]| {
    let Some((len, rest)) = data.split_first_chunk::<2>() else {
        return;
    };
    let len = usize::from(u16::from_le_bytes(*len)).min(rest.len());
    let (config, mut stream) = rest.split_at(len);
    let mut config = config.to_vec();
    if let Some(end) = config.len().checked_sub(CRC_LEN) {
        seal(&mut config, end);
    }
    let policy = policy_core::testing::tiny_policy_bytes();
    let Ok(mut c) = Controller::<4, 64, 16>::boot(&policy, &config) else {
        return;
    };
    let [lo, hi] = c.config().actuator;
    let n = c.config().channels.len();
    let mut sample = [0.0f64; 8];
    while let Some((present, tail)) = stream.split_first() {
        for (k, v) in sample.iter_mut().enumerate().take(n) {
            let bytes = tail.get(8 * k..8 * k + 8).unwrap_or(&[0; 8]);
            *v = f64::from_le_bytes(bytes.try_into().unwrap_or([0; 8]));
        }
        stream = tail.get(8 * n..).unwrap_or(&[]);
        let t = c.tick((present & 1 == 1).then_some(&sample[..n]));
        assert!(t.command.is_finite() && lo <= t.command && t.command <= hi);
    }
});
