/* STM32F405RG (netduinoplus2 in QEMU; the Crazyflie 2.x's MCU): 1 MiB flash, 128 KiB SRAM. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
