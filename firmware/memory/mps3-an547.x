/* MPS3 AN547 (Cortex-M55, SSE-300): the core boots secure, so code and data use the secure
   aliases of the ITCM (512 KiB) and DTCM (512 KiB). */
MEMORY
{
  FLASH : ORIGIN = 0x10000000, LENGTH = 512K
  RAM   : ORIGIN = 0x30000000, LENGTH = 512K
}
