//! The boards a deployment can fly on: each a QEMU machine with its core, clock, memory and
//! floating-point unit, and the Rust target and CPU its firmware is built for. The one table
//! every crate reads: `firmware/build.rs` writes the linker's `memory.x` from it
//! ([`Board::memory_x`]), `firmware-sim` runs QEMU and judges deadlines and footprints by it.
//!
//! Under `-icount shift=N` every instruction takes `2^N` ns of virtual time, and SysTick runs
//! at the board's core clock, so a SysTick tick is `clock / 1e9 * 2^N` ticks per instruction.
//! Each shift is the smallest that makes a tick shorter than one instruction (the counts
//! resolve to one instruction), while the 24-bit counter still spans the slowest tick.
//!
//! ```
//! use deployment::boards::{BOARDS, find};
//! let m4f = find("netduinoplus2").unwrap();
//! assert_eq!((m4f.core, m4f.triple, m4f.flash.bytes), ("Cortex-M4F", "thumbv7em-none-eabihf", 1 << 20));
//! assert_eq!(BOARDS.len(), 6);
//! assert!(find("esp32").is_none());
//! ```

/// A floating-point unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Fpu {
    /// None: floats in software.
    #[serde(rename = "none")]
    None,
    /// Single precision.
    #[serde(rename = "f32")]
    F32,
    /// Single and double precision.
    #[serde(rename = "f32+f64")]
    F32F64,
}

impl Fpu {
    /// Its name in reports: `none`, `f32` or `f32+f64`.
    ///
    /// ```
    /// assert_eq!(deployment::boards::Fpu::F32F64.name(), "f32+f64");
    /// ```
    pub const fn name(self) -> &'static str {
        match self {
            Fpu::None => "none",
            Fpu::F32 => "f32",
            Fpu::F32F64 => "f32+f64",
        }
    }
}

/// One memory region of a board's map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// First address.
    pub origin: u32,
    /// Size, bytes.
    pub bytes: u32,
}

/// One board: a QEMU machine and its firmware build.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Board {
    /// QEMU machine, and the firmware's board feature of the same name.
    pub machine: &'static str,
    /// The chip or kit QEMU models.
    pub chip: &'static str,
    /// The core, as users name it.
    pub core: &'static str,
    /// QEMU's `-cpu`.
    pub qemu_cpu: &'static str,
    /// Rust target triple.
    pub triple: &'static str,
    /// rustc's `-C target-cpu`.
    pub rustc_cpu: &'static str,
    /// `-icount shift`.
    pub icount_shift: u8,
    /// The board's core clock in QEMU (and SysTick's), Hz.
    pub clock_hz: u32,
    /// Whether the core has the DSP extension (SXTB16, SMLAD), which the int8 kernel uses.
    pub dsp: bool,
    /// Its floating-point unit.
    pub fpu: Fpu,
    /// Where the code and read-only data go (flash, or the SSRAM/ITCM QEMU boots from).
    pub flash: Region,
    /// Where the static data and the stack go.
    pub ram: Region,
    /// Bytes of the processor-in-the-loop firmware's boot-frame buffer (the policy file, the
    /// deployment config and the COBS overhead): the link's largest boot frame, 36 KiB,
    /// where the RAM holds it; 6.25 KiB on the 16 KiB micro:bit (a 64-64 int8 actor's
    /// 5,784-byte file fits) and on the M3 built alike.
    pub boot_buffer: u32,
}

const KIB: u32 = 1024;
const MIB: u32 = 1024 * KIB;
/// The link's largest boot frame (`controller::link::MAX_BOOT_FRAME`).
const LINK_BOOT_FRAME: u32 = 36 * KIB;
/// The boot buffer that leaves the micro:bit's 16 KiB room for the controller and its stack.
const SMALL_BOOT_BUFFER: u32 = 6 * KIB + 256;

/// Every board, smallest core first.
pub const BOARDS: [Board; 6] = [
    Board {
        machine: "microbit",
        chip: "nRF51822 (BBC micro:bit v1)",
        core: "Cortex-M0",
        qemu_cpu: "cortex-m0",
        triple: "thumbv6m-none-eabi",
        rustc_cpu: "cortex-m0",
        icount_shift: 6,
        clock_hz: 16_000_000,
        dsp: false,
        fpu: Fpu::None,
        flash: Region {
            origin: 0x0000_0000,
            bytes: 256 * KIB,
        },
        ram: Region {
            origin: 0x2000_0000,
            bytes: 16 * KIB,
        },
        boot_buffer: SMALL_BOOT_BUFFER,
    },
    Board {
        machine: "mps2-an385",
        chip: "MPS2 AN385: code in ZBT SSRAM1, data in SSRAM2/3",
        core: "Cortex-M3",
        qemu_cpu: "cortex-m3",
        triple: "thumbv7m-none-eabi",
        rustc_cpu: "cortex-m3",
        icount_shift: 6,
        clock_hz: 25_000_000,
        dsp: false,
        fpu: Fpu::None,
        flash: Region {
            origin: 0x0000_0000,
            bytes: 4 * MIB,
        },
        ram: Region {
            origin: 0x2000_0000,
            bytes: 4 * MIB,
        },
        boot_buffer: SMALL_BOOT_BUFFER,
    },
    Board {
        machine: "netduinoplus2",
        chip: "STM32F405RG (the Crazyflie 2.x's MCU)",
        core: "Cortex-M4F",
        qemu_cpu: "cortex-m4",
        triple: "thumbv7em-none-eabihf",
        rustc_cpu: "cortex-m4",
        icount_shift: 3,
        clock_hz: 168_000_000,
        dsp: true,
        fpu: Fpu::F32,
        flash: Region {
            origin: 0x0800_0000,
            bytes: MIB,
        },
        ram: Region {
            origin: 0x2000_0000,
            bytes: 128 * KIB,
        },
        boot_buffer: LINK_BOOT_FRAME,
    },
    Board {
        machine: "mps2-an500",
        chip: "MPS2 AN500: code in ZBT SSRAM1, data in SSRAM2/3",
        core: "Cortex-M7",
        qemu_cpu: "cortex-m7",
        triple: "thumbv7em-none-eabihf",
        rustc_cpu: "cortex-m7",
        icount_shift: 6,
        clock_hz: 25_000_000,
        dsp: true,
        fpu: Fpu::F32F64,
        flash: Region {
            origin: 0x0000_0000,
            bytes: 4 * MIB,
        },
        ram: Region {
            origin: 0x2000_0000,
            bytes: 4 * MIB,
        },
        boot_buffer: LINK_BOOT_FRAME,
    },
    Board {
        machine: "mps2-an505",
        chip: "MPS2 AN505 (IoT Kit): boots secure, so the secure aliases of SSRAM1 and SSRAM2",
        core: "Cortex-M33",
        qemu_cpu: "cortex-m33",
        triple: "thumbv8m.main-none-eabihf",
        rustc_cpu: "cortex-m33",
        icount_shift: 6,
        clock_hz: 20_000_000,
        dsp: true,
        fpu: Fpu::F32,
        flash: Region {
            origin: 0x1000_0000,
            bytes: 4 * MIB,
        },
        ram: Region {
            origin: 0x3800_0000,
            bytes: 2 * MIB,
        },
        boot_buffer: LINK_BOOT_FRAME,
    },
    Board {
        machine: "mps3-an547",
        chip: "MPS3 AN547 (SSE-300): boots secure, so the secure aliases of the ITCM and DTCM",
        core: "Cortex-M55",
        qemu_cpu: "cortex-m55",
        triple: "thumbv8m.main-none-eabihf",
        rustc_cpu: "cortex-m55",
        icount_shift: 6,
        clock_hz: 32_000_000,
        dsp: true,
        fpu: Fpu::F32F64,
        flash: Region {
            origin: 0x1000_0000,
            bytes: 512 * KIB,
        },
        ram: Region {
            origin: 0x3000_0000,
            bytes: 512 * KIB,
        },
        boot_buffer: LINK_BOOT_FRAME,
    },
];

/// The boot buffer of the board with this QEMU machine name, for a `const` (the firmware's
/// static buffer).
///
/// ```
/// assert_eq!(deployment::boards::boot_buffer_of("microbit"), Some(6400));
/// assert_eq!(deployment::boards::boot_buffer_of("esp32"), None);
/// assert_eq!(deployment::boards::boot_buffer_of("MICROBIT"), None);
/// ```
pub const fn boot_buffer_of(machine: &str) -> Option<u32> {
    // `find`'s exact comparison, by hand: `==` on strings is not `const`.
    const fn same(a: &[u8], b: &[u8]) -> bool {
        if a.len() != b.len() {
            return false;
        }
        let mut k = 0;
        while k < a.len() {
            if a[k] != b[k] {
                return false;
            }
            k += 1;
        }
        true
    }
    let mut i = 0;
    while i < BOARDS.len() {
        if same(BOARDS[i].machine.as_bytes(), machine.as_bytes()) {
            return Some(BOARDS[i].boot_buffer);
        }
        i += 1;
    }
    None
}

/// The board with this QEMU machine name.
///
/// ```
/// assert_eq!(deployment::boards::find("mps2-an500").unwrap().core, "Cortex-M7");
/// ```
pub fn find(machine: &str) -> Option<&'static Board> {
    BOARDS.iter().find(|b| b.machine == machine)
}

impl Board {
    /// How long `instructions` take at this core's clock, microseconds (one instruction per
    /// cycle: no flash wait states or pipeline effects).
    ///
    /// ```
    /// let m0 = deployment::boards::find("microbit").unwrap();
    /// assert_eq!(m0.tick_us(16_000), 1000.0);
    /// ```
    pub fn tick_us(&self, instructions: u64) -> f64 {
        instructions as f64 / f64::from(self.clock_hz) * 1e6
    }

    /// The linker's `memory.x` for this board (cortex-m-rt's `FLASH` and `RAM` regions).
    ///
    /// ```
    /// let m0 = deployment::boards::find("microbit").unwrap();
    /// let text = format!("{}", m0.memory_x());
    /// assert!(text.contains("RAM : ORIGIN = 0x20000000, LENGTH = 16384"));
    /// ```
    pub fn memory_x(&self) -> MemoryMap<'_> {
        MemoryMap(self)
    }
}

/// A board's memory map as a linker script ([`Board::memory_x`]).
pub struct MemoryMap<'a>(&'a Board);

impl core::fmt::Display for MemoryMap<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let b = self.0;
        writeln!(
            f,
            "/* {} ({}): written from deployment::boards. */",
            b.machine, b.chip
        )?;
        writeln!(f, "MEMORY\n{{")?;
        for (name, r) in [("FLASH", b.flash), ("RAM", b.ram)] {
            writeln!(
                f,
                "  {name} : ORIGIN = {:#010x}, LENGTH = {}",
                r.origin, r.bytes
            )?;
        }
        writeln!(f, "}}")
    }
}
