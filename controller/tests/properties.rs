//! The control task on hostile input: any config bytes and any sample stream give a typed
//! error or a command inside the actuator's reachable range, never a panic; the same inputs
//! give the same bits.

use controller::{BootError, Controller, Status};
use deployment::testing::{pendulum_deployment, pendulum_deployment_bytes};
use deployment::{Deployment, encode};
use policy_core::format::{CRC_LEN, seal};
use policy_core::testing::tiny_policy_bytes;
use proptest::prelude::*;

type Mcu<'a> = Controller<'a, 4, 64, 8>;

fn encoded(config: &Deployment) -> Vec<u8> {
    let mut buf = vec![0u8; 1024];
    let n = encode(config, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

fn recrc(bytes: &mut [u8]) {
    if let Some(end) = bytes.len().checked_sub(CRC_LEN) {
        seal(bytes, end);
    }
}

#[test]
fn boot_refuses_what_does_not_belong_together() {
    let policy = tiny_policy_bytes();
    let config = pendulum_deployment_bytes();
    assert!(Mcu::boot(&policy, &config).is_ok());
    // A policy wider than the compiled capacity.
    assert!(matches!(
        Controller::<4, 8, 8>::boot(&policy, &config),
        Err(BootError::Policy(policy_core::LoadError::TooWide { .. }))
    ));
    // A latency longer than the command history.
    let mut c = pendulum_deployment();
    c.latency_ticks = 8;
    assert_eq!(
        Mcu::boot(&policy, &encoded(&c)).unwrap_err(),
        BootError::LatencyTooLong
    );
    // A bundle for another plant.
    let mut c = pendulum_deployment();
    c.plant = heapless::String::try_from("mountain-car").unwrap();
    c.channels.truncate(2);
    c.filter = None;
    let err = Mcu::boot(&policy, &encoded(&c)).unwrap_err();
    assert!(matches!(err, BootError::WrongPlant { .. }), "{err}");
    assert_eq!(
        err.to_string(),
        "the policy was trained on `pendulum`, the deployment's plant is `mountain-car`"
    );
}

fn sample_strategy() -> impl Strategy<Value = Option<[f64; 2]>> {
    let value = prop_oneof![
        -4.0f64..4.0,
        -20.0f64..20.0,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-1e300),
    ];
    prop::option::weighted(0.9, [value.clone(), value])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Any sample stream: every command is finite and inside the reachable range, a
    /// fallback commands the safe action there, and a replay gives the same bits.
    #[test]
    fn any_sample_stream_gives_a_command_within_reach(
        stream in prop::collection::vec(sample_strategy(), 1..120),
    ) {
        let policy = tiny_policy_bytes();
        let config = pendulum_deployment_bytes();
        let mut c = Mcu::boot(&policy, &config).unwrap();
        let mut bits = Vec::new();
        for sample in &stream {
            let t = c.tick(sample.as_ref().map(|s| &s[..]));
            prop_assert!(t.command.is_finite());
            prop_assert!(t.bounds[0] <= t.command && t.command <= t.bounds[1]);
            prop_assert!((-2.0..=2.0).contains(&t.command));
            if t.status.fell_back() {
                prop_assert_eq!(t.command, 0.0f64.clamp(t.bounds[0], t.bounds[1]));
            }
            if sample.is_none() {
                prop_assert!(t.status.has(Status::SAMPLE_MISSING));
            }
            bits.push(t.command.to_bits());
        }
        c.reset();
        for (sample, b) in stream.iter().zip(&bits) {
            prop_assert_eq!(c.tick(sample.as_ref().map(|s| &s[..])).command.to_bits(), *b);
        }
    }

    /// Any config bytes behind a valid CRC: an error or a controller that ticks safely.
    #[test]
    fn mutated_configs_never_panic(
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        samples in prop::collection::vec(sample_strategy(), 1..20),
    ) {
        let policy = tiny_policy_bytes();
        let mut config = pendulum_deployment_bytes().to_vec();
        for (i, v) in edits {
            let i = 6 + i.index(config.len() - 6 - CRC_LEN);
            config[i] = v;
        }
        recrc(&mut config);
        if let Ok(mut c) = Mcu::boot(&policy, &config) {
            let [lo, hi] = c.config().actuator;
            for sample in &samples {
                let t = c.tick(sample.as_ref().map(|s| &s[..]));
                prop_assert!(t.command.is_finite() && lo <= t.command && t.command <= hi);
            }
        }
    }
}

#[test]
fn truncated_and_badly_framed_link_frames_are_typed_errors() {
    use controller::link::{HostFrame, LinkError, MAX_TICK_FRAME, TargetFrame, decode, encode};
    let mut sample = heapless::Vec::new();
    sample.extend_from_slice(&[3.1, 0.2]).unwrap();
    let mut buf = [0u8; MAX_TICK_FRAME];
    let n = encode(
        &HostFrame::Tick {
            sample: Some(sample),
        },
        &mut buf,
    )
    .unwrap();
    // Cut short: the COBS frame ends early.
    let mut cut = buf[..n / 2].to_vec();
    cut.push(0);
    assert_eq!(decode::<HostFrame>(&mut cut), Err(LinkError::Malformed));
    // A COBS code byte that points past the frame's end.
    let mut bad = buf[..n].to_vec();
    bad[0] = 0xFE;
    assert_eq!(decode::<HostFrame>(&mut bad), Err(LinkError::Malformed));
    // The same on the host's side, for the target's answers.
    let mut bad = vec![0x09, 0x01, 0x00];
    assert_eq!(decode::<TargetFrame>(&mut bad), Err(LinkError::Malformed));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Any bytes on the link decode to a frame or a typed error, never a panic.
    #[test]
    fn any_link_bytes_decode_or_are_refused(mut bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut copy = bytes.clone();
        let _ = controller::link::decode::<controller::link::HostFrame>(&mut bytes);
        let _ = controller::link::decode::<controller::link::TargetFrame>(&mut copy);
    }
}

#[test]
fn the_boards_boot_buffers_hold_what_the_link_sends() {
    for b in &deployment::boards::BOARDS {
        let buffer = b.boot_buffer as usize;
        assert!(buffer <= controller::link::MAX_BOOT_FRAME, "{}", b.machine);
        // Every board but the two smallest takes the link's largest boot frame.
        let small = matches!(b.machine, "microbit" | "mps2-an385");
        assert_eq!(
            buffer == controller::link::MAX_BOOT_FRAME,
            !small,
            "{}",
            b.machine
        );
    }
}
