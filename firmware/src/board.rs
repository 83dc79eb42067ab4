//! The board: its name and its first UART (the one QEMU connects to `-serial`), polled, no
//! interrupts, no DMA. Exactly one board feature is enabled per build.

#[cfg(not(any(
    feature = "netduinoplus2",
    feature = "microbit",
    feature = "mps2-an385",
    feature = "mps2-an500",
    feature = "mps2-an505",
    feature = "mps3-an547"
)))]
compile_error!("enable one board feature (see firmware/Cargo.toml)");

/// Writes a UART register.
fn write_reg(addr: usize, value: u32) {
    // SAFETY: `addr` is one of this board's UART registers (the constants below); nothing
    // else in the firmware drives the UART.
    unsafe { core::ptr::write_volatile(addr as *mut u32, value) }
}

/// Reads a UART register.
fn read_reg(addr: usize) -> u32 {
    // SAFETY: as for `write_reg`.
    unsafe { core::ptr::read_volatile(addr as *const u32) }
}

/// Bytes of the processor-in-the-loop boot frame's buffer: the board's, from
/// `deployment::boards` (on the micro:bit's 16 KiB of RAM, 6.25 KiB: the rest is the
/// controller, 2.4 KiB, and the stack, of which the boot, the deepest it goes, uses 6.6 KiB,
/// measured by painting it).
pub const BOOT_BUFFER: usize = match deployment::boards::boot_buffer_of(uart::BOARD) {
    Some(bytes) => bytes as usize,
    None => panic!("the board is missing from deployment::boards"),
};

/// The board's polled UART.
pub struct Uart;

#[cfg(feature = "netduinoplus2")]
mod uart {
    //! USART1 of the STM32F405 (RM0090, section 30.6).
    use super::{read_reg, write_reg};
    pub const BOARD: &str = "netduinoplus2";
    const BASE: usize = 0x4001_1000;
    const SR: usize = BASE;
    const DR: usize = BASE + 0x04;
    const CR1: usize = BASE + 0x0C;
    /// SR: a byte was received; the transmit register is empty.
    const SR_RXNE: u32 = 1 << 5;
    const SR_TXE: u32 = 1 << 7;
    /// CR1: USART, transmitter and receiver enabled.
    const CR1_UE_TE_RE: u32 = (1 << 13) | (1 << 3) | (1 << 2);

    pub fn enable() {
        write_reg(CR1, CR1_UE_TE_RE);
    }
    pub fn write_byte(b: u8) {
        while read_reg(SR) & SR_TXE == 0 {}
        write_reg(DR, u32::from(b));
    }
    /// Reading DR after RXNE clears RXNE.
    pub fn read_byte() -> u8 {
        while read_reg(SR) & SR_RXNE == 0 {}
        read_reg(DR) as u8
    }
}

#[cfg(feature = "microbit")]
mod uart {
    //! UART0 of the nRF51822 (nRF51 Series Reference Manual v3.0, section 29).
    use super::{read_reg, write_reg};
    pub const BOARD: &str = "microbit";
    const BASE: usize = 0x4000_2000;
    const TASKS_STARTRX: usize = BASE;
    const TASKS_STARTTX: usize = BASE + 0x008;
    const EVENTS_RXDRDY: usize = BASE + 0x108;
    const EVENTS_TXDRDY: usize = BASE + 0x11C;
    const ENABLE: usize = BASE + 0x500;
    const RXD: usize = BASE + 0x518;
    const TXD: usize = BASE + 0x51C;
    /// ENABLE: the UART (not the UARTE) is on.
    const ENABLED: u32 = 4;

    pub fn enable() {
        write_reg(ENABLE, ENABLED);
        write_reg(TASKS_STARTTX, 1);
        write_reg(TASKS_STARTRX, 1);
    }
    /// TXDRDY rises when the byte has gone; it is cleared before the next.
    pub fn write_byte(b: u8) {
        write_reg(TXD, u32::from(b));
        while read_reg(EVENTS_TXDRDY) == 0 {}
        write_reg(EVENTS_TXDRDY, 0);
    }
    /// The event is cleared before RXD is read: reading RXD raises it again if more bytes
    /// wait in the receive FIFO.
    pub fn read_byte() -> u8 {
        while read_reg(EVENTS_RXDRDY) == 0 {}
        write_reg(EVENTS_RXDRDY, 0);
        read_reg(RXD) as u8
    }
}

#[cfg(any(
    feature = "mps2-an385",
    feature = "mps2-an500",
    feature = "mps2-an505",
    feature = "mps3-an547"
))]
mod uart {
    //! UART0 of the MPS2/MPS3 FPGA images: Arm's CMSDK APB UART (CMSDK TRM DDI 0479C,
    //! section 4.3).
    use super::{read_reg, write_reg};
    #[cfg(feature = "mps2-an385")]
    pub const BOARD: &str = "mps2-an385";
    #[cfg(feature = "mps2-an500")]
    pub const BOARD: &str = "mps2-an500";
    #[cfg(feature = "mps2-an505")]
    pub const BOARD: &str = "mps2-an505";
    #[cfg(feature = "mps3-an547")]
    pub const BOARD: &str = "mps3-an547";
    #[cfg(any(feature = "mps2-an385", feature = "mps2-an500"))]
    const BASE: usize = 0x4000_4000;
    /// The secure alias (the core runs secure).
    #[cfg(feature = "mps2-an505")]
    const BASE: usize = 0x5020_0000;
    #[cfg(feature = "mps3-an547")]
    const BASE: usize = 0x5930_3000;
    const DATA: usize = BASE;
    const STATE: usize = BASE + 0x004;
    const CTRL: usize = BASE + 0x008;
    const BAUDDIV: usize = BASE + 0x010;
    /// STATE: transmit buffer full; receive buffer full.
    const STATE_TX_FULL: u32 = 1 << 0;
    const STATE_RX_FULL: u32 = 1 << 1;
    /// CTRL: transmitter and receiver enabled.
    const CTRL_TX_RX: u32 = 0b11;
    /// The smallest divider the UART accepts (16): the link's speed is QEMU's, not a baud rate.
    const MIN_BAUDDIV: u32 = 16;

    pub fn enable() {
        write_reg(BAUDDIV, MIN_BAUDDIV);
        write_reg(CTRL, CTRL_TX_RX);
    }
    pub fn write_byte(b: u8) {
        while read_reg(STATE) & STATE_TX_FULL != 0 {}
        write_reg(DATA, u32::from(b));
    }
    /// Reading DATA clears RX_FULL.
    pub fn read_byte() -> u8 {
        while read_reg(STATE) & STATE_RX_FULL == 0 {}
        read_reg(DATA) as u8
    }
}

/// The board this firmware was built for, by its QEMU machine name.
pub use uart::BOARD;

impl Uart {
    /// Enables the UART's transmitter and receiver.
    pub fn new() -> Self {
        uart::enable();
        Uart
    }

    /// Sends one byte, waiting for room.
    pub fn write_byte(&mut self, b: u8) {
        uart::write_byte(b)
    }

    /// Waits for one byte.
    pub fn read_byte(&mut self) -> u8 {
        uart::read_byte()
    }
}

impl Default for Uart {
    fn default() -> Self {
        Self::new()
    }
}
