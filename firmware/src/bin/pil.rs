//! Processor in the loop: the control task on the Cortex-M4F, driven tick by tick by
//! `firmware-sim run --target qemu:netduinoplus2` over USART1 (`controller::link`'s frames).
//! It boots the `controller` crate from the policy file and deployment config the host sends
//! (the same checks as from flash: on any error it refuses, and answers every tick with a bad
//! frame), then answers each sample with the command, the status word and the tick's SysTick
//! count (instructions under `-icount`, through the calibration it reports at boot).
#![no_std]
#![no_main]

use controller::link::{self, HostFrame, LinkError, MAX_BOOT_FRAME, MAX_TICK_FRAME, TargetFrame};
use controller::{Controller, mcu};
use cortex_m_rt::entry;
use firmware::{Timer, Usart1, exit};
use panic_semihosting as _;

type Mcu = Controller<'static, { mcu::LAYERS }, { mcu::WIDTH }, { mcu::QUEUE }>;

fn send(uart: &mut Usart1, frame: &TargetFrame) {
    let mut out = [0u8; MAX_TICK_FRAME + link::MAX_ERROR + 16];
    if let Ok(n) = link::encode(frame, &mut out) {
        uart.write(&out[..n]);
    }
}

#[entry]
fn main() -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);
    let mut uart = Usart1::new();
    let (calibration_instructions, calibration_ticks) = firmware::calibrate(&mut timer);
    send(
        &mut uart,
        &TargetFrame::Ready {
            calibration_instructions,
            calibration_ticks,
        },
    );
    // The boot frame's buffer lives as long as the controller that borrows the policy in it.
    let Some(boot) = cortex_m::singleton!(: [u8; MAX_BOOT_FRAME] = [0; MAX_BOOT_FRAME]) else {
        exit(false)
    };
    // The first frame must boot the controller. If it does not (a bad frame, a refused
    // bundle), the target refuses every frame after it: it never drives the actuator.
    let booted: Result<Mcu, TargetFrame> = match uart.read_frame(boot) {
        None => Err(TargetFrame::BadFrame(LinkError::TooLong)),
        Some(n) => match link::decode::<HostFrame<'static>>(&mut boot[..n]) {
            Ok(HostFrame::Boot { policy, config }) => Mcu::boot(policy, config).map_err(|e| {
                let mut text = heapless::String::new();
                let _ = core::fmt::write(&mut text, format_args!("{e}"));
                TargetFrame::Booted { error: Some(text) }
            }),
            Ok(_) => Err(TargetFrame::BadFrame(LinkError::OutOfOrder)),
            Err(e) => Err(TargetFrame::BadFrame(e)),
        },
    };
    let mut controller = match booted {
        Ok(c) => {
            send(&mut uart, &TargetFrame::Booted { error: None });
            c
        }
        Err(reply) => {
            send(&mut uart, &reply);
            loop {
                let mut buf = [0u8; MAX_TICK_FRAME];
                let _ = uart.read_frame(&mut buf);
                send(&mut uart, &TargetFrame::BadFrame(LinkError::OutOfOrder));
            }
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
