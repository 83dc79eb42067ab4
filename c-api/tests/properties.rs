//! Whatever bytes C passes, every function answers with a code and never panics (a panic in
//! an `extern "C"` function aborts the program): arbitrary files to the loaders and the
//! control task's boot, arbitrary frames to the link decoder, arbitrary golden-vector files;
//! and a policy or config with any one bit flipped never loads (each is under a CRC).

use ddpg_mcu::*;
use proptest::prelude::*;

#[repr(C, align(16))]
struct Storage([u8; 4096]);

fn fixture(name: &str) -> Vec<u8> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/policies/");
    std::fs::read(format!("{dir}{name}")).expect("the fixture")
}

fn boot(policy: &[u8], config: &[u8]) -> ddpg_error {
    let mut s = Box::new(Storage([0; 4096]));
    unsafe {
        ddpg_controller_boot(
            s.0.as_mut_ptr().cast(),
            s.0.len(),
            policy.as_ptr(),
            policy.len(),
            config.as_ptr(),
            config.len(),
        )
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_files_are_refused_with_a_code(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let mut s = Box::new(Storage([0; 4096]));
        let p = s.0.as_mut_ptr().cast();
        let e = unsafe { ddpg_policy_load(p, s.0.len(), bytes.as_ptr(), bytes.len()) };
        prop_assert_ne!(e, ddpg_error::DDPG_OK);
        prop_assert_ne!(unsafe { ddpg_policy_check(bytes.as_ptr(), bytes.len()) }, ddpg_error::DDPG_OK);
        prop_assert_ne!(boot(&bytes, &bytes), ddpg_error::DDPG_OK);
        let (mut n, mut o, mut a) = (0, 0, 0);
        let e = unsafe { ddpg_golden_info(bytes.as_ptr(), bytes.len(), &mut n, &mut o, &mut a) };
        prop_assert_ne!(e, ddpg_error::DDPG_OK);
    }

    #[test]
    fn arbitrary_frames_decode_or_are_refused(mut frame in proptest::collection::vec(any::<u8>(), 1..256)) {
        let mut out = std::mem::MaybeUninit::<ddpg_host_frame>::zeroed();
        let e = unsafe { ddpg_link_decode(frame.as_mut_ptr(), frame.len(), out.as_mut_ptr()) };
        prop_assert!(e == ddpg_error::DDPG_OK || e == ddpg_error::DDPG_ERR_LINK_MALFORMED);
        if e == ddpg_error::DDPG_OK {
            let f = unsafe { out.assume_init() };
            prop_assert!(f.sample_len <= DDPG_LINK_MAX_SAMPLE);
        }
    }

    #[test]
    fn a_policy_or_a_config_with_a_flipped_bit_never_boots(bit in 0usize..(8 * 5784 + 8 * 160)) {
        let (mut policy, mut config) = (fixture("pendulum-td3-tiny-int8.policy"), fixture("pendulum.config"));
        prop_assert_eq!(boot(&policy, &config), ddpg_error::DDPG_OK);
        let (bits_p, bits_c) = (8 * policy.len(), 8 * config.len());
        let bit = bit % (bits_p + bits_c);
        if bit < bits_p {
            policy[bit / 8] ^= 1 << (bit % 8);
        } else {
            config[(bit - bits_p) / 8] ^= 1 << ((bit - bits_p) % 8);
        }
        prop_assert_ne!(boot(&policy, &config), ddpg_error::DDPG_OK);
    }
}
