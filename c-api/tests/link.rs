//! The link helpers speak `controller::link`'s frames: what the host encodes decodes here,
//! and what is encoded here decodes on the host as the frame it stands for.

use controller::link::{self, HostFrame, LinkError, TargetFrame};
use ddpg_mcu::*;

fn decode_host(frame: &HostFrame) -> Result<(ddpg_host_frame, Vec<u8>), ddpg_error> {
    let mut buf = vec![0u8; 256];
    let n = link::encode(frame, &mut buf).unwrap();
    buf.truncate(n);
    let mut out = std::mem::MaybeUninit::<ddpg_host_frame>::zeroed();
    let e = unsafe { ddpg_link_decode(buf.as_mut_ptr(), n, out.as_mut_ptr()) };
    // The decoded frame's pointers point into buf, returned with it.
    (e == ddpg_error::DDPG_OK)
        .then(|| (unsafe { out.assume_init() }, buf))
        .ok_or(e)
}

#[test]
fn host_frames_decode_with_their_bytes_in_place() {
    let (policy, config) = ([1u8, 2, 3, 0, 5], [9u8, 8]);
    let (f, buf) = decode_host(&HostFrame::Boot {
        policy: &policy,
        config: &config,
    })
    .unwrap();
    assert_eq!(f.kind, ddpg_host_kind::DDPG_HOST_BOOT);
    let range = buf.as_ptr_range();
    assert!(range.contains(&f.policy) && range.contains(&f.config));
    let bytes = |p: *const u8, n| unsafe { std::slice::from_raw_parts(p, n) }.to_vec();
    assert_eq!(bytes(f.policy, f.policy_len), policy);
    assert_eq!(bytes(f.config, f.config_len), config);

    let mut sample = heapless::Vec::new();
    sample.extend_from_slice(&[3.1, f64::NAN]).unwrap();
    let (f, _) = decode_host(&HostFrame::Tick {
        sample: Some(sample),
    })
    .unwrap();
    assert_eq!(
        (f.kind, f.has_sample, f.sample_len),
        (ddpg_host_kind::DDPG_HOST_TICK, 1, 2)
    );
    assert!(f.sample[0] == 3.1 && f.sample[1].is_nan());
    let (f, _) = decode_host(&HostFrame::Tick { sample: None }).unwrap();
    assert_eq!((f.kind, f.has_sample), (ddpg_host_kind::DDPG_HOST_TICK, 0));
    let (f, _) = decode_host(&HostFrame::Reset).unwrap();
    assert_eq!(f.kind, ddpg_host_kind::DDPG_HOST_RESET);

    let mut garbage = [0x05u8, 0x07, 0x00];
    let mut out = std::mem::MaybeUninit::<ddpg_host_frame>::zeroed();
    let e = unsafe { ddpg_link_decode(garbage.as_mut_ptr(), 3, out.as_mut_ptr()) };
    assert_eq!(e, ddpg_error::DDPG_ERR_LINK_MALFORMED);
    let e = unsafe { ddpg_link_decode(garbage.as_mut_ptr(), 3, std::ptr::null_mut()) };
    assert_eq!(e, ddpg_error::DDPG_ERR_NULL_POINTER);
}

fn target(encode: impl FnOnce(*mut u8, usize, *mut usize) -> ddpg_error) -> TargetFrame {
    let mut buf = [0u8; 256];
    let mut n = 0;
    assert_eq!(
        encode(buf.as_mut_ptr(), buf.len(), &mut n),
        ddpg_error::DDPG_OK
    );
    assert_eq!(buf[n - 1], 0, "a COBS frame ends in its delimiter");
    link::decode::<TargetFrame>(&mut buf[..n]).unwrap()
}

#[test]
fn target_frames_decode_on_the_host_as_the_frames_they_stand_for() {
    let ready = target(|o, c, w| unsafe { ddpg_link_ready(200_000, 200_016, o, c, w) });
    assert_eq!(
        ready,
        TargetFrame::Ready {
            calibration_instructions: 200_000,
            calibration_ticks: 200_016
        }
    );
    let ok = target(|o, c, w| unsafe { ddpg_link_booted(0, o, c, w) });
    assert_eq!(ok, TargetFrame::Booted { error: None });
    let crc = ddpg_error::DDPG_ERR_BAD_CRC as i32;
    let refused = target(|o, c, w| unsafe { ddpg_link_booted(crc, o, c, w) });
    assert!(
        matches!(&refused, TargetFrame::Booted { error: Some(e) } if e.contains("CRC")),
        "{refused:?}"
    );
    assert_eq!(
        target(|o, c, w| unsafe { ddpg_link_reset(o, c, w) }),
        TargetFrame::Reset
    );
    let tick = ddpg_tick {
        command: -1.25,
        policy_action: f64::NAN,
        bounds: [-2.0, 2.0],
        margin: 0.0,
        status: DDPG_TICK_NO_ESTIMATE,
    };
    match target(|o, c, w| unsafe { ddpg_link_tick(&tick, 1234, o, c, w) }) {
        TargetFrame::Tick {
            command,
            policy_action,
            status,
            ticks,
        } => {
            assert_eq!(
                (command, status, ticks),
                (-1.25, DDPG_TICK_NO_ESTIMATE, 1234)
            );
            assert!(policy_action.is_nan());
        }
        other => panic!("{other:?}"),
    }
    for (why, want) in [
        (ddpg_link_refusal::DDPG_LINK_MALFORMED, LinkError::Malformed),
        (ddpg_link_refusal::DDPG_LINK_TOO_LONG, LinkError::TooLong),
        (
            ddpg_link_refusal::DDPG_LINK_OUT_OF_ORDER,
            LinkError::OutOfOrder,
        ),
    ] {
        let got = target(|o, c, w| unsafe { ddpg_link_bad_frame(why as i32, o, c, w) });
        assert_eq!(got, TargetFrame::BadFrame(want));
    }
    let mut small = [0u8; 4];
    let mut n = 0;
    let e = unsafe { ddpg_link_tick(&tick, 1, small.as_mut_ptr(), small.len(), &mut n) };
    assert_eq!(e, ddpg_error::DDPG_ERR_BUFFER_TOO_SMALL);
}
