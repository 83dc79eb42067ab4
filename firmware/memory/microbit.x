/* nRF51822 (BBC micro:bit v1 in QEMU's `microbit`, Cortex-M0): 256 KiB flash, 16 KiB SRAM. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 16K
}
