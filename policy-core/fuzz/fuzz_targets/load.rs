//! Any bytes given to the loader: an error or a valid policy, never a panic; and any policy
//! that loads acts on finite and non-finite observations without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use policy_core::{Policy, Scratch, ScratchF32};

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = Policy::<8, 256>::load(data) {
        let obs_dim = usize::from(p.header().obs_dim);
        let act_dim = usize::from(p.header().act_dim);
        let mut obs = [0.0f32; 256];
        for (i, o) in obs.iter_mut().enumerate() {
            *o = (i as f32 - 100.0) * 1e3;
        }
        let mut action = [0.0f32; 256];
        let _ = p.act(&obs[..obs_dim], &mut Scratch::new(), &mut action[..act_dim]);
        let _ = p.act_f32(&obs[..obs_dim], &mut ScratchF32::new(), &mut action[..act_dim]);
        obs[0] = f32::NAN;
        assert!(p.act(&obs[..obs_dim], &mut Scratch::new(), &mut action[..act_dim]).is_err());
    }
});
