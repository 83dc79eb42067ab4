//! Any bytes, with the trailing CRC-32 made right: the fuzzer's mutations reach the header
//! and payload checks behind the CRC (widths, activations, lengths, ranges). An error or a
//! valid policy, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use policy_core::format::{CRC_LEN, seal};
use policy_core::{Policy, Scratch, ScratchF32};

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    let Some(end) = bytes.len().checked_sub(CRC_LEN) else {
        return;
    };
    seal(&mut bytes, end);
    if let Ok(p) = Policy::<8, 256>::load(&bytes) {
        let obs_dim = usize::from(p.header().obs_dim);
        let act_dim = usize::from(p.header().act_dim);
        let obs = [1e30f32; 256];
        let mut action = [0.0f32; 256];
        let _ = p.act(&obs[..obs_dim], &mut Scratch::new(), &mut action[..act_dim]);
        let _ = p.act_f32(&obs[..obs_dim], &mut ScratchF32::new(), &mut action[..act_dim]);
    }
});
