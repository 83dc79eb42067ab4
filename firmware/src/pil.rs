//! Processor in the loop: the control task on the board, driven tick by tick by
//! `firmware-sim run --target qemu:<machine>` over QEMU's standard input and output
//! (`controller::link`'s frames, through semihosting: [`Link`]).
//! [`run`] boots the `controller` crate from the policy file and deployment config the host
//! sends (the same checks as from flash: on any error it refuses, and answers every tick with
//! a bad frame), then answers each sample with the command, the status word and the tick's
//! SysTick count (instructions under `-icount`, through the calibration it reports at boot).
//!
//! Generic over the plant model, so a firmware crate of a user's own plant is one line
//! (`examples/dc-motor/firmware`), [`processor_in_the_loop!`](crate::processor_in_the_loop):
//!
//! ```ignore
//! #![no_std]
//! #![no_main]
//! firmware::processor_in_the_loop!(envs::Episode<dc_motor::DcMotor>);
//! ```

use controller::link::{self, HostFrame, LinkError, MAX_TICK_FRAME, TargetFrame};
use envs::Model;
use policy_core::format::Aligned;

use crate::{BOOT_BUFFER, Mcu, Timer, exit};

/// Bytes the link reads from the host per semihosting call, at most: a pendulum tick's frame
/// is about 30 (a call costs a trap, so a frame should take one or two).
const READ_CHUNK: usize = 48;

/// The link to the host: QEMU's standard input and output, reached through Arm semihosting
/// (`SYS_OPEN` of `:tt`, `SYS_READ`, `SYS_WRITE`; Arm's "Semihosting for AArch32 and AArch64"
/// 2.0, chapter 6). QEMU serves each call whole, where its emulated UARTs deliver one byte per
/// turn of its main loop: 20 pendulum episodes (4,000 ticks) in the loop took 13.0 s of wall
/// time over the STM32's USART and 0.5 s here (2026-12-21, netduinoplus2, both pinned to one
/// CPU). The tick's instructions are timed around the controller alone, so the link costs
/// none of them.
pub struct Link {
    input: usize,
    output: cortex_m_semihosting::hio::HostStream,
    /// Bytes read but not yet taken: `chunk[taken..filled]`.
    chunk: [u8; READ_CHUNK],
    taken: usize,
    filled: usize,
}

impl Link {
    /// Opens QEMU's standard input and output; `None` without a semihosting host.
    pub fn open() -> Option<Link> {
        // SAFETY: SYS_OPEN reads the NUL-terminated name (length 3 without its NUL) and
        // writes nothing of ours; mode 0 is "r", which `:tt` maps to the host's standard input.
        let input = unsafe { cortex_m_semihosting::syscall!(OPEN, c":tt".as_ptr(), 0, 3) };
        let output = cortex_m_semihosting::hio::hstdout().ok()?;
        (input as isize >= 0).then_some(Link {
            input,
            output,
            chunk: [0; READ_CHUNK],
            taken: 0,
            filled: 0,
        })
    }

    /// Sends `frame`, encoded. A frame that does not encode is not sent (the host then times
    /// out naming the missing answer). Out of line: its buffer is then not on the stack while
    /// the controller boots, the deepest the stack goes.
    #[inline(never)]
    pub fn send(&mut self, frame: &TargetFrame) {
        let mut out = [0u8; MAX_TICK_FRAME + link::MAX_ERROR + 16];
        if let Ok(n) = link::encode(frame, &mut out)
            && self.output.write_all(&out[..n]).is_err()
        {
            exit(false)
        }
    }

    /// The next byte from the host; ends the program when the host has closed the link.
    fn read_byte(&mut self) -> u8 {
        if self.taken == self.filled {
            let chunk = &mut self.chunk;
            // SAFETY: SYS_READ writes at most `chunk.len()` bytes into `chunk`, which is ours
            // and live for the call; it returns how many of them it did not write.
            let left = unsafe {
                cortex_m_semihosting::syscall!(READ, self.input, chunk.as_mut_ptr(), chunk.len())
            };
            // All of it left: the host closed the link; more than asked: an error (-1).
            match READ_CHUNK.checked_sub(left) {
                Some(0) => exit(true),
                Some(read) => (self.taken, self.filled) = (0, read),
                None => exit(false),
            }
        }
        let b = self.chunk[self.taken];
        self.taken += 1;
        b
    }

    /// Reads one COBS frame (through its zero delimiter) into `buf`; returns its length, or
    /// `None` if it did not fit (the rest of that frame is skipped).
    pub fn read_frame(&mut self, buf: &mut [u8]) -> Option<usize> {
        let mut n = 0;
        let mut overflow = false;
        loop {
            let b = self.read_byte();
            match buf.get_mut(n) {
                Some(slot) if !overflow => {
                    *slot = b;
                    n += 1;
                }
                _ => overflow = true,
            }
            if b == 0 {
                return (!overflow).then_some(n);
            }
        }
    }
}

/// The binary's `main`: the reset handler's entry point, a static for the control task of
/// plant model `$plant` (a static cannot be generic, so the binary declares it), and [`run`].
#[macro_export]
macro_rules! processor_in_the_loop {
    ($plant:ty) => {
        #[$crate::entry]
        fn main() -> ! {
            let Some(slot) = $crate::__cortex_m::singleton!(
                : Option<$crate::Mcu<'static, $plant>> = None
            ) else {
                $crate::exit(false)
            };
            $crate::pil::run::<$plant>(slot)
        }
    };
}

/// Serves the link for ever with the control task of plant model `M`, booted into `slot`
/// (a bundle for another plant is refused at boot).
///
/// The boot frame's buffer and the controller, which borrows the policy in it, are statics:
/// the stack keeps its whole room (on the micro:bit, 16 KiB of RAM hold everything, and a
/// stack grown into the buffer would overwrite the policy's weights).
pub fn run<M: Model>(slot: &'static mut Option<Mcu<'static, M>>) -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);
    let Some(mut host) = Link::open() else {
        exit(false)
    };
    let (calibration_instructions, calibration_ticks) = crate::calibrate(&mut timer);
    host.send(&TargetFrame::Ready {
        calibration_instructions,
        calibration_ticks,
    });
    // The boot frame's buffer lives as long as the controller that borrows the policy in it.
    let Some(buf) = cortex_m::singleton!(: Aligned<[u8; BOOT_BUFFER]> = Aligned([0; BOOT_BUFFER]))
    else {
        exit(false)
    };
    // The first frame must boot the controller. If it does not (a bad frame, a refused
    // bundle), the target refuses every frame after it: it never drives the actuator.
    match boot(&mut host, &mut buf.0, slot) {
        Some(controller) => serve(controller, &mut host, &mut timer),
        None => refuse(&mut host),
    }
}

/// Reads the boot frame into `buf` and boots the controller from it into `slot`, answering
/// `Booted`; or answers why not and returns `None`. The controller is written in place into
/// the static `slot` and this function's temporaries leave the stack before the tick loop: the
/// micro:bit has 16 KiB of RAM for everything.
///
/// The policy file is moved to the start of `buf` (aligned) first: in the frame it follows a
/// tag and a length, and the DSP kernel reads its weights with aligned loads, as from flash.
#[inline(never)]
fn boot<M: Model>(
    host: &mut Link,
    buf: &'static mut [u8],
    slot: &'static mut Option<Mcu<'static, M>>,
) -> Option<&'static mut Mcu<'static, M>> {
    let base = buf.as_ptr() as usize;
    let at = |s: &[u8]| s.as_ptr() as usize - base..s.as_ptr() as usize - base + s.len();
    let parts = match host.read_frame(buf) {
        None => Err(TargetFrame::BadFrame(LinkError::TooLong)),
        Some(n) => match link::decode::<HostFrame<'_>>(&mut buf[..n]) {
            Ok(HostFrame::Boot { policy, config }) => Ok((at(policy), at(config))),
            Ok(_) => Err(TargetFrame::BadFrame(LinkError::OutOfOrder)),
            Err(e) => Err(TargetFrame::BadFrame(e)),
        },
    };
    let refusal = match parts {
        Ok((mut policy, config)) => {
            // The config follows the policy in the frame, so the move leaves it whole.
            if config.start >= policy.len() {
                buf.copy_within(policy.clone(), 0);
                policy = 0..policy.len();
            }
            let buf: &'static [u8] = buf;
            match Mcu::boot_into(slot, &buf[policy], &buf[config]) {
                Ok(()) => {
                    host.send(&TargetFrame::Booted { error: None });
                    return slot.as_mut();
                }
                Err(e) => booted_with(&e),
            }
        }
        Err(refusal) => refusal,
    };
    host.send(&refusal);
    None
}

/// The answer to a refused bundle: why, in words. Out of line, as `Policy::load` is: the
/// boot is the deepest the stack goes.
#[inline(never)]
fn booted_with(e: &controller::BootError) -> TargetFrame {
    let mut text = heapless::String::new();
    let _ = core::fmt::write(&mut text, format_args!("{e}"));
    TargetFrame::Booted { error: Some(text) }
}

/// Answers every frame after a failed boot as out of order: the target never drives the
/// actuator.
#[inline(never)]
fn refuse(host: &mut Link) -> ! {
    loop {
        let mut buf = [0u8; MAX_TICK_FRAME];
        let _ = host.read_frame(&mut buf);
        host.send(&TargetFrame::BadFrame(LinkError::OutOfOrder));
    }
}

/// The tick loop. Out of line, so that its buffers are not on the stack while the controller
/// boots, the deepest the stack goes: on the micro:bit the boot needs 8 KiB of stack with them
/// and 7 KiB without, of the 7.7 KiB the boot buffer leaves.
#[inline(never)]
fn serve<M: Model>(controller: &mut Mcu<'_, M>, host: &mut Link, timer: &mut Timer) -> ! {
    let mut buf = [0u8; MAX_TICK_FRAME];
    loop {
        let Some(n) = host.read_frame(&mut buf) else {
            host.send(&TargetFrame::BadFrame(LinkError::TooLong));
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
        host.send(&reply);
    }
}
