//! The simulated firmware: a fixed-period control loop that owns a policy exactly as the
//! microcontroller would, with sensor and actuator models, a timing budget, safety bounds, the
//! clarabel CBF-QP safety filter and fault injection.
//!
//! Not here: the policy arithmetic (`policy-core`), the plants (`envs`), training (`trainer`).
//!
//! The control loop arrives with the firmware-sim issue; until then this crate only fixes its
//! place in the workspace.
