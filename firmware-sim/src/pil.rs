//! Processor in the loop: the firmware's control task running on an emulated Cortex-M under
//! QEMU, driven tick by tick over QEMU's standard input and output, which the firmware reaches
//! through semihosting (`controller::link`'s COBS-framed postcard messages; one end of a Unix
//! socket pair is QEMU's stdin and stdout). The host sends the policy file and the deployment config at
//! boot and each tick's sensor sample; the target answers with its command, status word and
//! the tick's SysTick count, which under `-icount` converts to instructions through
//! the calibration the target reports at boot.

use std::io::{BufRead, BufReader, Write};
use std::os::fd::OwnedFd;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use rustix::thread::{CpuSet, sched_getaffinity, sched_setaffinity};

use controller::link::{self, HostFrame, MAX_BOOT_FRAME, MAX_TICK_FRAME, TargetFrame};

use crate::targets::{self, TargetSpec};

/// How long the host waits for one answer (QEMU's start included).
const TIMEOUT: Duration = Duration::from_secs(30);

/// Where the target runs: a QEMU machine and the PIL firmware's ELF.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// The core and its QEMU machine.
    pub spec: &'static TargetSpec,
    /// The PIL firmware (`firmware/`'s `pil` binary).
    pub elf: PathBuf,
}

impl Target {
    /// Parses `qemu:<machine>` with the ELF to run.
    ///
    /// ```
    /// use firmware_sim::pil::Target;
    /// let t = Target::parse("qemu:netduinoplus2", "pil".as_ref()).unwrap();
    /// assert_eq!(t.spec.core, "Cortex-M4F");
    /// assert!(Target::parse("jlink:stm32", "pil".as_ref()).is_err());
    /// ```
    pub fn parse(spec: &str, elf: &Path) -> Result<Target, PilError> {
        Ok(Target {
            spec: machine(spec)?,
            elf: elf.to_path_buf(),
        })
    }
}

/// The target a `qemu:<machine>` argument names.
///
/// ```
/// assert_eq!(firmware_sim::pil::machine("qemu:microbit").unwrap().core, "Cortex-M0");
/// assert!(firmware_sim::pil::machine("microbit").is_err());
/// ```
pub fn machine(spec: &str) -> Result<&'static TargetSpec, PilError> {
    spec.strip_prefix("qemu:")
        .and_then(targets::find)
        .ok_or_else(|| PilError::UnknownTarget(spec.to_string()))
}

/// The processor-in-the-loop link failed.
#[derive(Debug, thiserror::Error)]
pub enum PilError {
    /// Not `qemu:<machine>` with a known machine.
    #[error("unknown target `{0}`: expected qemu:<machine>, one of {machines}", machines = targets::machine_list())]
    UnknownTarget(String),
    /// The firmware ELF is missing.
    #[error(
        "{}: no PIL firmware there; build it with `firmware-sim build-firmware --target qemu:{machine} --scenario <the run's scenario>`", elf.display()
    )]
    NoFirmware {
        /// Where it was looked for.
        elf: PathBuf,
        /// The target's machine.
        machine: &'static str,
    },
    /// QEMU could not be started or reached.
    #[error("QEMU: {0}")]
    Qemu(String),
    /// The target answered with a frame the host could not decode, or out of step.
    #[error("target: {0}")]
    Protocol(String),
    /// The target's controller refused the bundle.
    #[error("target refused to boot: {0}")]
    Refused(String),
    /// The bundle's boot frame is longer than the target's boot buffer.
    #[error(
        "the bundle's boot frame ({frame} bytes: the policy file {policy}, the deployment config {config}) is larger than the {core} ({machine})'s boot buffer ({buffer} bytes); `trainer export --int8-only` writes a smaller policy file (5,784 bytes for a 64-64 actor)"
    )]
    BootTooLong {
        /// The frame, bytes.
        frame: usize,
        /// The policy file, bytes.
        policy: usize,
        /// The deployment config, bytes.
        config: usize,
        /// The target's core.
        core: &'static str,
        /// Its machine.
        machine: &'static str,
        /// Its boot buffer, bytes.
        buffer: u32,
    },
}

/// One tick as the target computed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RemoteTick {
    /// The command.
    pub command: f64,
    /// The policy's action (NaN if it did not run).
    pub policy_action: f64,
    /// The status word.
    pub status: u16,
    /// Instructions of the controller's tick.
    pub instructions: u64,
}

/// The calling thread, and the QEMU it spawns (a child inherits its spawner's CPUs), pinned to
/// one CPU for a run, and unpinned when it ends. The link is a ping-pong between the two
/// processes; on two CPUs each hand-over wakes a sleeping CPU, and on this project's virtual
/// machines that is the run's cost: 20 pendulum episodes (4,000 ticks) took 2.9 s across two
/// CPUs and 0.5 s on one (2026-12-21, netduinoplus2). Runs started one after another take the
/// CPUs in turn, so parallel runs do not share one.
struct Pinned {
    /// The thread's CPUs before (None: pinning failed, and nothing is restored).
    before: Option<CpuSet>,
}

impl Pinned {
    fn next_cpu() -> Pinned {
        static STARTED: AtomicUsize = AtomicUsize::new(0);
        let Ok(allowed) = sched_getaffinity(None) else {
            return Pinned { before: None };
        };
        let cpus: Vec<usize> = (0..CpuSet::MAX_CPU)
            .filter(|&c| allowed.is_set(c))
            .collect();
        let Some(&cpu) = cpus.get(STARTED.fetch_add(1, Ordering::Relaxed) % cpus.len().max(1))
        else {
            return Pinned { before: None };
        };
        let mut one = CpuSet::new();
        one.set(cpu);
        Pinned {
            before: sched_setaffinity(None, &one).is_ok().then_some(allowed),
        }
    }
}

impl Drop for Pinned {
    fn drop(&mut self) {
        if let Some(before) = &self.before {
            let _ = sched_setaffinity(None, before);
        }
    }
}

/// A running target. Use it on the thread that started it: that thread is pinned to QEMU's
/// CPU until it is dropped.
pub struct Pil {
    qemu: Child,
    link: BufReader<UnixStream>,
    /// Instructions per SysTick tick, from the boot calibration.
    instructions_per_tick: f64,
    _pinned: Pinned,
}

impl Drop for Pil {
    fn drop(&mut self) {
        let _ = self.qemu.kill();
        let _ = self.qemu.wait();
    }
}

impl Pil {
    /// Starts QEMU with the PIL firmware and boots its controller from `policy` and `config`.
    pub fn start(target: &Target, policy: &[u8], config: &[u8]) -> Result<Pil, PilError> {
        if !target.elf.is_file() {
            return Err(PilError::NoFirmware {
                elf: target.elf.clone(),
                machine: target.spec.machine,
            });
        }
        let io = |e: std::io::Error| PilError::Qemu(e.to_string());
        // A socket, not pipes: its reads time out when the target stops answering.
        let (ours, theirs) = UnixStream::pair().map_err(io)?;
        let theirs_out = theirs.try_clone().map_err(io)?;
        ours.set_read_timeout(Some(TIMEOUT)).map_err(io)?;
        let pinned = Pinned::next_cpu();
        let qemu = target
            .spec
            .qemu(&target.elf)
            // The serial port unused and stdio the semihosting link's alone.
            .args(["-serial", "null"])
            .stdin(Stdio::from(OwnedFd::from(theirs)))
            .stdout(Stdio::from(OwnedFd::from(theirs_out)))
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| PilError::Qemu(format!("qemu-system-arm: {e}")))?;
        let mut pil = Pil {
            qemu,
            link: BufReader::new(ours),
            instructions_per_tick: 0.0,
            _pinned: pinned,
        };
        match pil.receive()? {
            TargetFrame::Ready {
                calibration_instructions,
                calibration_ticks,
            } => {
                pil.instructions_per_tick =
                    f64::from(calibration_instructions) / f64::from(calibration_ticks.max(1));
            }
            other => return Err(PilError::Protocol(format!("expected Ready, got {other:?}"))),
        }
        let mut frame = vec![0u8; MAX_BOOT_FRAME + 64];
        let boot = HostFrame::Boot { policy, config };
        match pil.exchange(&boot, &mut frame)? {
            TargetFrame::Booted { error: None } => Ok(pil),
            TargetFrame::BadFrame(controller::link::LinkError::TooLong) => {
                Err(PilError::BootTooLong {
                    // The frame `exchange` sent (it encoded without error).
                    frame: link::encode(&boot, &mut frame).map_or(frame.len(), |n| n),
                    policy: policy.len(),
                    config: config.len(),
                    core: target.spec.core,
                    machine: target.spec.machine,
                    buffer: target.spec.boot_buffer,
                })
            }
            TargetFrame::Booted { error: Some(e), .. } => Err(PilError::Refused(e.to_string())),
            other => Err(PilError::Protocol(format!(
                "expected Booted, got {other:?}"
            ))),
        }
    }

    /// Sends one frame and reads the answer.
    fn exchange(&mut self, frame: &HostFrame<'_>, buf: &mut [u8]) -> Result<TargetFrame, PilError> {
        let n = link::encode(frame, buf).map_err(|e| PilError::Protocol(e.to_string()))?;
        self.send_raw(&buf[..n])?;
        self.receive()
    }

    /// Sends bytes as they are (for tests of the target's handling of bad frames).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), PilError> {
        self.link
            .get_mut()
            .write_all(bytes)
            .map_err(|e| PilError::Qemu(e.to_string()))
    }

    /// Reads the target's next frame.
    pub fn receive(&mut self) -> Result<TargetFrame, PilError> {
        let mut reply = Vec::with_capacity(MAX_TICK_FRAME);
        self.link
            .read_until(0, &mut reply)
            .map_err(|e| PilError::Qemu(format!("no answer: {e}")))?;
        if reply.last() != Some(&0) {
            return Err(self.closed());
        }
        link::decode(&mut reply).map_err(|e| PilError::Protocol(e.to_string()))
    }

    /// Why the link closed: QEMU's exit and what it said, if it has ended (a panic's message
    /// comes through semihosting on its stderr).
    fn closed(&mut self) -> PilError {
        std::thread::sleep(Duration::from_millis(100));
        match self.qemu.try_wait() {
            Ok(Some(status)) => {
                let mut err = String::new();
                if let Some(mut e) = self.qemu.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                PilError::Qemu(format!("exited {status}: {}", err.trim()))
            }
            _ => PilError::Protocol("the link closed mid-frame".into()),
        }
    }

    /// Power-up state on the target (a new episode).
    pub fn reset(&mut self) -> Result<(), PilError> {
        let mut buf = [0u8; MAX_TICK_FRAME];
        match self.exchange(&HostFrame::Reset, &mut buf)? {
            TargetFrame::Reset => Ok(()),
            other => Err(PilError::Protocol(format!("expected Reset, got {other:?}"))),
        }
    }

    /// One tick on the target.
    pub fn tick(&mut self, sample: Option<&[f64]>) -> Result<RemoteTick, PilError> {
        let sample = match sample {
            Some(s) => Some(
                heapless::Vec::from_slice(s)
                    .map_err(|_| PilError::Protocol("sample wider than a state".into()))?,
            ),
            None => None,
        };
        let mut buf = [0u8; MAX_TICK_FRAME];
        match self.exchange(&HostFrame::Tick { sample }, &mut buf)? {
            TargetFrame::Tick {
                command,
                policy_action,
                status,
                ticks,
            } => Ok(RemoteTick {
                command,
                policy_action,
                status,
                instructions: (f64::from(ticks) * self.instructions_per_tick).round() as u64,
            }),
            other => Err(PilError::Protocol(format!("expected Tick, got {other:?}"))),
        }
    }
}
