//! Any bytes as an image policy, with the trailing CRC-32 made right so that the mutations
//! reach the convolutions' checks (sizes, kernels, strides, the chain, the scratch's
//! capacities): an error or a policy that acts on any image of its size, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use policy_core::format::{CRC_LEN, seal};
use policy_core::{PixelPolicy, PixelScratch};

type Camera<'a> = PixelPolicy<'a, 8, 2048, 65536, 1024>;

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    let Some(end) = bytes.len().checked_sub(CRC_LEN) else {
        return;
    };
    seal(&mut bytes, end);
    if let Ok(p) = Camera::load(&bytes) {
        let image: Vec<u8> = (0..usize::from(p.header().obs_dim)).map(|i| i as u8).collect();
        let mut action = vec![0.0f32; usize::from(p.header().act_dim)];
        let mut scratch = Box::new(PixelScratch::new());
        p.act(&image, &mut scratch, &mut action).unwrap();
        assert!(action.iter().all(|a| a.is_finite()));
    }
});
