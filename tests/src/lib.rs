//! End-to-end tests across crates: they drive the workspace the way a user does (train a
//! policy, export it, run it in the firmware simulator; later the firmware under QEMU) and
//! check what comes out.
//!
//! Not here: unit and property tests, which live beside the code they test. The tests are in
//! `tests/tests/`; `tests/fixtures/` holds the Gymnasium reference trajectories and a trained
//! 64-64 pendulum policy (with its golden vectors) for the simulator's and firmware's tests.
