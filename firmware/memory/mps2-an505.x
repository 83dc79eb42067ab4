/* MPS2 AN505 (Cortex-M33, IoT Kit): the core boots secure, so code and data use the secure
   aliases of ZBT SSRAM1 (4 MiB) and SSRAM2 (2 MiB). */
MEMORY
{
  FLASH : ORIGIN = 0x10000000, LENGTH = 4M
  RAM   : ORIGIN = 0x38000000, LENGTH = 2M
}
