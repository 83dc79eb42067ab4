//! The DC motor's control task in the loop: `firmware::pil::run` for its model. Everything else
//! (the link, the boot checks, the timing, the board) is the `firmware` crate's, unedited.
#![no_std]
#![no_main]
#![forbid(unsafe_code)]

#[firmware::entry]
fn main() -> ! {
    firmware::pil::run::<envs::Episode<dc_motor::DcMotor>>()
}
