//! A deployment config for documentation examples, property tests and the fuzzer: a pendulum
//! at 20 Hz with 12-bit-style channel ranges, one tick of latency and a swing-rate barrier.

use crate::{Channel, Deployment, FilterSettings, encode};
use safety_filter::Barrier;

/// Capacity of [`pendulum_deployment_bytes`]' buffer.
pub const DEPLOYMENT_CAPACITY: usize = 512;

/// A valid pendulum deployment.
pub fn pendulum_deployment() -> Deployment {
    let mut channels = heapless::Vec::new();
    let _ = channels.push(Channel {
        low: -core::f64::consts::PI,
        high: core::f64::consts::PI,
        wrap: true,
        max_residual: Some(0.05),
    });
    let _ = channels.push(Channel {
        low: -16.0,
        high: 16.0,
        wrap: false,
        max_residual: Some(0.5),
    });
    let mut barriers = heapless::Vec::new();
    let _ = barriers.push(Barrier::SwingRate {
        angle: 0,
        rate: 1,
        max_rate: 5.9,
        gravity_gain: 15.0,
    });
    Deployment {
        plant: heapless::String::try_from("pendulum").unwrap_or_default(),
        control_period_s: 0.05,
        prediction_steps: 1,
        prediction_arithmetic: crate::Arithmetic::F32,
        compensate_latency: true,
        safe_action: 0.0,
        actuator: [-2.0, 2.0],
        rate_limit: Some(40.0),
        channels,
        latency_ticks: 1,
        max_predicted_ticks: 10,
        filter: Some(FilterSettings {
            alpha: 5.0,
            slack_weight: 1e4,
            barriers,
        }),
    }
}

/// [`pendulum_deployment`], encoded.
pub fn pendulum_deployment_bytes() -> heapless::Vec<u8, DEPLOYMENT_CAPACITY> {
    let mut buf = [0u8; DEPLOYMENT_CAPACITY];
    let n = encode(&pendulum_deployment(), &mut buf).unwrap_or(0);
    heapless::Vec::from_slice(&buf[..n]).unwrap_or_default()
}
