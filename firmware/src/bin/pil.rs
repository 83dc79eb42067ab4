//! Processor in the loop: the control task on the board, driven tick by tick by
//! `firmware-sim run --target qemu:<machine>` over the board's UART (`controller::link`'s frames).
//! It boots the `controller` crate from the policy file and deployment config the host sends
//! (the same checks as from flash: on any error it refuses, and answers every tick with a bad
//! frame), then answers each sample with the command, the status word and the tick's SysTick
//! count (instructions under `-icount`, through the calibration it reports at boot).
#![no_std]
#![no_main]

use controller::link::{self, HostFrame, LinkError, MAX_TICK_FRAME, TargetFrame};
use controller::{Controller, mcu};
use cortex_m_rt::entry;
use firmware::{BOOT_BUFFER, Timer, Uart, exit};
use panic_semihosting as _;

type Mcu = Controller<'static, { mcu::LAYERS }, { mcu::WIDTH }, { mcu::QUEUE }>;

fn send(uart: &mut Uart, frame: &TargetFrame) {
    let mut out = [0u8; MAX_TICK_FRAME + link::MAX_ERROR + 16];
    if let Ok(n) = link::encode(frame, &mut out) {
        uart.write(&out[..n]);
    }
}

/// Reads the boot frame into `buf` and boots the controller from it into `slot`, answering
/// `Booted`; or answers why not and returns `None`. The controller is written in place into
/// a static and this function's temporaries leave the stack before the tick loop: the
/// micro:bit has 16 KiB of RAM for everything.
#[inline(never)]
fn boot(
    uart: &mut Uart,
    buf: &'static mut [u8],
    slot: &'static mut Option<Mcu>,
) -> Option<&'static mut Mcu> {
    let refusal = match uart.read_frame(buf) {
        None => TargetFrame::BadFrame(LinkError::TooLong),
        Some(n) => match link::decode::<HostFrame<'static>>(&mut buf[..n]) {
            Ok(HostFrame::Boot { policy, config }) => match Mcu::boot_into(slot, policy, config) {
                Ok(()) => {
                    send(uart, &TargetFrame::Booted { error: None });
                    return slot.as_mut();
                }
                Err(e) => {
                    let mut text = heapless::String::new();
                    let _ = core::fmt::write(&mut text, format_args!("{e}"));
                    TargetFrame::Booted { error: Some(text) }
                }
            },
            Ok(_) => TargetFrame::BadFrame(LinkError::OutOfOrder),
            Err(e) => TargetFrame::BadFrame(e),
        },
    };
    send(uart, &refusal);
    None
}

#[entry]
fn main() -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);
    let mut uart = Uart::new();
    let (calibration_instructions, calibration_ticks) = firmware::calibrate(&mut timer);
    send(
        &mut uart,
        &TargetFrame::Ready {
            calibration_instructions,
            calibration_ticks,
        },
    );
    // The boot frame's buffer lives as long as the controller that borrows the policy in it.
    let Some(buf) = cortex_m::singleton!(: [u8; BOOT_BUFFER] = [0; BOOT_BUFFER]) else {
        exit(false)
    };
    // The first frame must boot the controller. If it does not (a bad frame, a refused
    // bundle), the target refuses every frame after it: it never drives the actuator.
    let Some(slot) = cortex_m::singleton!(: Option<Mcu> = None) else {
        exit(false)
    };
    let Some(controller) = boot(&mut uart, buf, slot) else {
        loop {
            let mut buf = [0u8; MAX_TICK_FRAME];
            let _ = uart.read_frame(&mut buf);
            send(&mut uart, &TargetFrame::BadFrame(LinkError::OutOfOrder));
        }
    };
    let mut buf = [0u8; MAX_TICK_FRAME];
    loop {
        let Some(n) = uart.read_frame(&mut buf) else {
            send(&mut uart, &TargetFrame::BadFrame(LinkError::TooLong));
            continue;
        };
        let reply = match link::decode::<HostFrame>(&mut buf[..n]) {
            Ok(HostFrame::Tick { sample }) => {
                let (tick, ticks) = timer.time(|| controller.tick(sample.as_deref()));
                TargetFrame::Tick {
                    command: tick.command,
                    policy_action: tick.policy_action,
                    status: tick.status.0,
                    ticks,
                }
            }
            Ok(HostFrame::Reset) => {
                controller.reset();
                TargetFrame::Reset
            }
            Ok(HostFrame::Boot { .. }) => TargetFrame::BadFrame(LinkError::OutOfOrder),
            Err(e) => TargetFrame::BadFrame(e),
        };
        send(&mut uart, &reply);
    }
}
