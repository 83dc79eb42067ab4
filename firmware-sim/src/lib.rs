//! The simulated firmware: a fixed-period control loop that owns a policy exactly as the
//! microcontroller would (loaded from the policy file's bytes), with sensor and actuator
//! models, a modelled timing budget, safety bounds checked on the true state, the clarabel
//! CBF-QP safety filter beside the embedded closed form, and fault injection.
//!
//! The world ([`world::World`]: sensors, actuator, the plant between ticks, a plant that is
//! not the model) is also what `trainer train --deployment` trains in.
//!
//! Not here: the policy arithmetic (`policy-core`), the plants (`envs`), the embedded filter
//! (`safety-filter`), training (`trainer`).
//!
//! ```no_run
//! use firmware_sim::{firmware::FilterKind, scenario::Scenario, sim::{run, RunOptions}};
//! let scenario = Scenario::load("pendulum").unwrap().resolve().unwrap();
//! let bytes = std::fs::read("runs/pendulum.policy").unwrap();
//! let options = RunOptions { episodes: 100, filter: FilterKind::CbfQp, seed: 0, progress: false, target: None };
//! let report = run(&scenario, &bytes, &options).unwrap();
//! assert!(report.passed, "{:?}", report.failures);
//! report.write(std::path::Path::new("out")).unwrap();
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod baseline;
pub mod cli;
pub mod firmware;
pub mod fit;
pub mod mismatch;
pub mod pil;
pub mod qp;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod targets;
pub mod timing;
pub mod world;
