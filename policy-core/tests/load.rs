//! Loading: the round trip, every typed refusal, and a property test that corrupts, truncates
//! and bit-flips policy files and requires an error or a valid policy, never a panic, and
//! that every policy that loads acts without panicking on any finite observation.

use policy_core::format::{
    CRC_LEN, EncodeError, Header, LayerData, MAGIC, VERSION, WEIGHTS_ALIGN, encode, seal,
};
use policy_core::layout;
use policy_core::testing::tiny_policy_bytes;
use policy_core::{ActError, LoadError, Policy, Scratch, ScratchF32};
use proptest::prelude::*;

type Tiny<'a> = Policy<'a, 4, 64>;

#[test]
fn a_written_policy_loads_with_its_header() {
    let bytes = tiny_policy_bytes();
    let p = Tiny::load(&bytes).unwrap();
    let h: &Header = p.header();
    assert_eq!((h.obs_dim, h.act_dim, h.layers.len()), (3, 1, 3));
    assert_eq!(p.env(), "pendulum");
    assert_eq!(p.macs(), 3 * 16 + 16 * 16 + 16);
    let mut a = [0.0f32];
    p.act(&[0.5, -0.5, 1.0], &mut Scratch::new(), &mut a)
        .unwrap();
    let mut b = [0.0f32];
    p.act_f32(&[0.5, -0.5, 1.0], &mut ScratchF32::new(), &mut b)
        .unwrap();
    assert!(a[0].abs() <= 2.0 && b[0].abs() <= 2.0);
    // Deterministic: the same observation, the same bits.
    let mut again = [0.0f32];
    p.act(&[0.5, -0.5, 1.0], &mut Scratch::new(), &mut again)
        .unwrap();
    assert_eq!(a[0].to_bits(), again[0].to_bits());
}

#[test]
fn each_kind_of_bad_file_gets_its_own_error() {
    let good = tiny_policy_bytes();
    assert_eq!(Tiny::load(b"").unwrap_err(), LoadError::BadMagic);
    assert_eq!(Tiny::load(b"PNG\x89rest").unwrap_err(), LoadError::BadMagic);
    let mut v = good.clone();
    v[4] = 9;
    assert_eq!(
        Tiny::load(&v).unwrap_err(),
        LoadError::UnsupportedVersion(9)
    );
    assert_eq!(Tiny::load(&good[..5]).unwrap_err(), LoadError::Truncated);
    assert_eq!(
        Tiny::load(&good[..good.len() - 1]).unwrap_err(),
        LoadError::Truncated
    );
    let mut flipped = good.clone();
    let last = flipped.len() - 10;
    flipped[last] ^= 0x40;
    assert!(matches!(
        Tiny::load(&flipped).unwrap_err(),
        LoadError::BadCrc { .. }
    ));
    for old in [1u16, 2] {
        let mut v = good.clone();
        v[4..6].copy_from_slice(&old.to_le_bytes());
        assert_eq!(
            Tiny::load(&v).unwrap_err(),
            LoadError::UnsupportedVersion(old)
        );
    }
    let mut longer = good.clone();
    longer.push(0).unwrap();
    assert!(matches!(
        Tiny::load(&longer).unwrap_err(),
        LoadError::Inconsistent(_)
    ));
    assert_eq!(
        Policy::<4, 8>::load(&good).unwrap_err(),
        LoadError::TooWide {
            found: 16,
            capacity: 8
        }
    );
    assert_eq!(
        Policy::<2, 64>::load(&good).unwrap_err(),
        LoadError::TooManyLayers {
            found: 3,
            capacity: 2
        }
    );
    assert_eq!(&good[..4], &MAGIC);
}

/// `good` with `edit` applied to its layers (the weights are still packed), encoded.
fn edited<'a>(good: &'a [u8], edit: impl FnOnce(&mut [LayerData<'a>])) -> Vec<u8> {
    let p = Tiny::load(good).unwrap();
    let (header, mut payload) = (p.header().clone(), p.payload().clone());
    edit(&mut payload.layers);
    let mut out = vec![0u8; 8192];
    let n = encode(&header, &payload, &mut out).unwrap();
    out.truncate(n);
    out
}

#[test]
fn the_packed_layout_is_checked_behind_a_valid_crc() {
    let good = tiny_policy_bytes();
    // A non-zero weight where the layout pads (input 3 of the first layer's row 0).
    let mut weights = Tiny::load(&good).unwrap().payload().layers[0]
        .weights
        .to_vec();
    weights[layout::offset(0, 3, 3)] = 1;
    let bias = [1u8; 4 * 4];
    let cases: [(Vec<u8>, &str); 3] = [
        (
            edited(&good, |l| l[0].weights = &weights),
            "weights padding is not zero",
        ),
        (edited(&good, |l| l[1].shift = 60), "shift out of range"),
        (
            edited(&good, |l| l[2].bias = &bias),
            "bias padding is not zero",
        ),
    ];
    for (bad, why) in cases {
        assert_eq!(Tiny::load(&bad).unwrap_err(), LoadError::Inconsistent(why));
    }
    // The zeros before the weights, which align them, are checked too.
    let weights_at = {
        let p = Tiny::load(&good).unwrap();
        p.payload().layers[0].weights.as_ptr() as usize - good.as_ptr() as usize
    };
    assert_eq!(weights_at % WEIGHTS_ALIGN, 0);
    let mut padded = good.clone();
    if padded[weights_at - 1] == 0 {
        padded[weights_at - 1] = 7;
        recrc(&mut padded);
        assert_eq!(
            Tiny::load(&padded).unwrap_err(),
            LoadError::Inconsistent("padding before the weights")
        );
    }
    // Weights that are not the packed length of their shape are not written at all.
    let short = [0u8; 12];
    let p = Tiny::load(&good).unwrap();
    let (header, mut payload) = (p.header().clone(), p.payload().clone());
    payload.layers[0].weights = &short;
    assert_eq!(
        encode(&header, &payload, &mut [0u8; 8192]).unwrap_err(),
        EncodeError::Layout
    );
}

#[test]
fn bad_observations_are_errors_the_caller_can_act_on() {
    let bytes = tiny_policy_bytes();
    let p = Tiny::load(&bytes).unwrap();
    let mut s = Scratch::new();
    let mut a = [0.0f32];
    assert_eq!(
        p.act(&[0.0, f32::INFINITY, 0.0], &mut s, &mut a),
        Err(ActError::NonFiniteObservation { index: 1 })
    );
    assert_eq!(
        p.act(&[f32::NAN, 0.0, 0.0], &mut s, &mut a),
        Err(ActError::NonFiniteObservation { index: 0 })
    );
    assert_eq!(
        p.act(&[0.0, 0.0], &mut s, &mut a),
        Err(ActError::ObservationLength {
            expected: 3,
            got: 2
        })
    );
    assert_eq!(
        p.act(&[0.0; 3], &mut s, &mut [0.0; 2]),
        Err(ActError::ActionLength {
            expected: 1,
            got: 2
        })
    );
}

/// CRC-32 detects every single-bit error, so no flipped bit anywhere in the file (header
/// included: activations, widths, the environment name) loads.
#[test]
fn every_single_bit_flip_is_refused() {
    let good = tiny_policy_bytes();
    for i in 0..good.len() {
        for bit in 0..8 {
            let mut v = good.clone();
            v[i] ^= 1 << bit;
            assert!(Tiny::load(&v).is_err(), "byte {i} bit {bit} loaded");
        }
    }
}

/// Makes the trailing CRC right again, so mutations reach the checks behind it.
fn recrc(bytes: &mut [u8]) {
    if let Some(end) = bytes.len().checked_sub(CRC_LEN) {
        seal(bytes, end);
    }
}

fn exercise(bytes: &[u8]) {
    if let Ok(p) = Tiny::load(bytes) {
        let obs_dim = usize::from(p.header().obs_dim);
        let act_dim = usize::from(p.header().act_dim);
        let obs = [1e30f32, -1e30, 0.0, 3.0, -7.5, 1e-30, 2.0, -2.0];
        let mut action = [0.0f32; 64];
        let _ = p.act(
            &obs[..obs_dim.min(8)],
            &mut Scratch::new(),
            &mut action[..act_dim],
        );
        let _ = p.act_f32(
            &obs[..obs_dim.min(8)],
            &mut ScratchF32::new(),
            &mut action[..act_dim],
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn bit_flips_never_panic(flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..8)) {
        let mut bytes = tiny_policy_bytes();
        for (i, bit) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= 1 << bit;
        }
        exercise(&bytes);
    }

    #[test]
    fn truncations_are_refused(cut in any::<prop::sample::Index>()) {
        let bytes = tiny_policy_bytes();
        let cut = cut.index(bytes.len());
        prop_assert!(Tiny::load(&bytes[..cut]).is_err());
    }

    #[test]
    fn random_bytes_never_panic(mut bytes in prop::collection::vec(any::<u8>(), 0..600), with_magic in any::<bool>()) {
        if with_magic && bytes.len() >= 6 {
            bytes[..4].copy_from_slice(&MAGIC);
            bytes[4..6].copy_from_slice(&VERSION.to_le_bytes());
            recrc(&mut bytes);
        }
        exercise(&bytes);
    }

    /// Header mutations behind a valid CRC: a wrong width, activation, layer count, env name
    /// or payload length is refused by the architecture checks, or loads as a policy that
    /// acts without panicking.
    #[test]
    fn header_mutations_behind_a_valid_crc_never_panic(
        edits in prop::collection::vec((0usize..48, any::<u8>()), 1..6),
    ) {
        let mut bytes = tiny_policy_bytes();
        for (i, v) in edits {
            bytes[6 + i] = v;
        }
        recrc(&mut bytes);
        exercise(&bytes);
    }

    #[test]
    fn any_finite_observation_gives_a_bounded_action(obs in prop::array::uniform3(-1e30f32..1e30)) {
        let bytes = tiny_policy_bytes();
        let p = Tiny::load(&bytes).unwrap();
        let mut a = [0.0f32];
        p.act(&obs, &mut Scratch::new(), &mut a).unwrap();
        prop_assert!((-2.0..=2.0).contains(&a[0]));
        p.act_f32(&obs, &mut ScratchF32::new(), &mut a).unwrap();
        prop_assert!((-2.0..=2.0).contains(&a[0]));
    }
}
