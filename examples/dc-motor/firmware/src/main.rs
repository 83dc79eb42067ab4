//! The DC motor's control task in the loop: `firmware::pil::run` for its model. Everything else
//! (the link, the boot checks, the timing, the board) is the `firmware` crate's, unedited.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

firmware::processor_in_the_loop!(envs::Episode<dc_motor::DcMotor>);
