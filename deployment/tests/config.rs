//! The deployment config on hostile input: each kind of bad config gets its own typed error,
//! any bytes decode to a config or an error (never a panic), and no single flipped bit of a
//! valid config is accepted.

use deployment::testing::{pendulum_deployment, pendulum_deployment_bytes};
use deployment::{Deployment, DeploymentError, decode, encode};
use proptest::prelude::*;

fn encoded(config: &Deployment) -> Vec<u8> {
    let mut buf = vec![0u8; 1024];
    let n = encode(config, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

#[test]
fn each_kind_of_bad_config_gets_its_own_error() {
    let good = pendulum_deployment_bytes();
    assert!(decode(&good).is_ok());
    assert_eq!(decode(b"").unwrap_err(), DeploymentError::Truncated);
    assert_eq!(decode(b"DCF").unwrap_err(), DeploymentError::Truncated);
    assert_eq!(
        decode(b"XXXXXXXXXXXX").unwrap_err(),
        DeploymentError::BadMagic
    );
    let mut v = good.to_vec();
    v[4] = 7;
    assert_eq!(
        decode(&v).unwrap_err(),
        DeploymentError::UnsupportedVersion(7)
    );
    let mut v = good.to_vec();
    v[10] ^= 0x10;
    assert_eq!(decode(&v).unwrap_err(), DeploymentError::BadCrc);
    assert_eq!(
        decode(&good[..good.len() - 3]).unwrap_err(),
        DeploymentError::BadCrc
    );
    // A bound of NaN is refused behind a valid CRC.
    let mut c = pendulum_deployment();
    if let Some(f) = c.filter.as_mut() {
        f.barriers[0] = safety_filter::Barrier::SwingRate {
            angle: 0,
            rate: 1,
            max_rate: f64::NAN,
            gravity_gain: 15.0,
        };
    }
    assert!(matches!(
        decode(&encoded(&c)).unwrap_err(),
        DeploymentError::Invalid(_)
    ));
    let mut c = pendulum_deployment();
    c.plant = heapless::String::try_from("reacher").unwrap();
    assert!(matches!(
        decode(&encoded(&c)),
        Err(DeploymentError::Invalid(_))
    ));
}

#[test]
fn the_prediction_steps_are_checked_once_here() {
    for steps in [0, deployment::MAX_PREDICTION_STEPS + 1] {
        let mut c = pendulum_deployment();
        c.prediction_steps = steps;
        assert_eq!(
            decode(&encoded(&c)).unwrap_err(),
            DeploymentError::Invalid("prediction steps out of range")
        );
    }
}

#[test]
fn every_board_has_a_memory_map_the_linker_reads() {
    for b in &deployment::boards::BOARDS {
        let text = b.memory_x().to_string();
        assert!(
            text.contains("FLASH : ORIGIN = ") && text.contains("RAM : ORIGIN = "),
            "{text}"
        );
        assert!(
            b.flash.bytes >= 64 * 1024 && b.ram.bytes >= 16 * 1024,
            "{}",
            b.machine
        );
        // Code and data do not overlap.
        let (f, r) = (b.flash, b.ram);
        assert!(
            f.origin + f.bytes <= r.origin || r.origin + r.bytes <= f.origin,
            "{}",
            b.machine
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_bytes_decode_to_a_config_or_an_error(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = decode(&bytes);
        let _ = deployment::plant_of(&bytes);
    }

    #[test]
    fn no_flipped_bit_of_a_valid_config_is_accepted(bit in 0usize..(8 * 200)) {
        let mut v = pendulum_deployment_bytes().to_vec();
        let bit = bit % (8 * v.len());
        v[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(decode(&v).is_err());
    }
}
