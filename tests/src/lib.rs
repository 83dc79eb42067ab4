//! End-to-end tests across crates: they drive the workspace's commands (`trainer`, later
//! `firmware-sim` and the firmware under QEMU) the way a user does and check what comes out.
//!
//! Not here: unit and property tests, which live beside the code they test. The tests are in
//! `tests/tests/`; this library holds what they share.
