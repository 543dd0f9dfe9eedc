/* QEMU mps2-an500 (Cortex-M7). Code runs from ZBT SSRAM1 at 0x0 (4 MiB, our "flash").
 *
 * The robot board's budget is 1 MiB of SRAM, so exactly 1 MiB of ZBT SSRAM2/3 is declared:
 * the link fails when the firmware's statics exceed it.
 *
 * The stack sits at the BOTTOM of that 1 MiB (64 KiB, growing down towards 0x1fffffff, where
 * nothing is mapped) and the statics above it: an overflow faults instead of silently
 * corrupting .bss. The stack is painted at reset (cortex-m-rt `paint-stack`) so the firmware
 * can report its measured peak. STACK + RAM = 1 MiB.
 */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  STACK : ORIGIN = 0x20000000, LENGTH = 64K
  RAM   : ORIGIN = 0x20010000, LENGTH = 1M - 64K
}

_stack_start = ORIGIN(STACK) + LENGTH(STACK);
_stack_end = ORIGIN(STACK);
