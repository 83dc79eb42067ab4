# The C firmware: pil.elf (the control task in the loop) and golden.elf (the golden vectors),
# for QEMU's netduinoplus2 (Cortex-M4F) or microbit (Cortex-M0), built with Debian's
# gcc-arm-none-eabi and newlib-nano against libddpg_mcu.a:
#
#   make BOARD=netduinoplus2 PLANT=pendulum POLICY=../../tests/fixtures/policies/pendulum-td3-tiny.policy
#   firmware-sim run --policy <a policy> --scenario pendulum --target qemu:netduinoplus2 \
#       --firmware build/netduinoplus2/pil.elf
#
# The board's memory map, boot buffer, Rust target and CPU come from deployment::boards.
BOARD ?= netduinoplus2
# The policy (and its .golden) that golden.elf embeds.
POLICY ?= ../../tests/fixtures/policies/pendulum-td3-tiny.policy
# The one plant the control task flies (pendulum or cartpole-swingup), as the Rust firmware
# links the one its deployment names; empty: a library that boots every plant.
PLANT ?=
ROOT := ../..
BUILD ?= build/$(BOARD)
CARGO ?= cargo

board = $(shell cd $(ROOT) && $(CARGO) run -q -p deployment --example board -- $(1) $(BOARD))
TRIPLE := $(call board,triple)
RUSTC_CPU := $(call board,rustc-cpu)
BOOT_BUFFER := $(call board,boot-buffer)
# The staticlib with the Rust firmware's settings (the workspace's `mcu` profile), built as a
# staticlib alone (with the rlib beside it the Rust symbols stay global and LTO keeps their
# calls: 87 instructions more per inference on the M4F, 2026-12-22) and without the camera
# policies this firmware does not run (their layer norm and second caller of the int8 kernel).
LIB_DIR ?= $(ROOT)/target/c-firmware
LIB := $(LIB_DIR)/$(TRIPLE)/mcu/libddpg_mcu.a

ifeq ($(BOARD),netduinoplus2)
CPU := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
else ifeq ($(BOARD),microbit)
CPU := -mcpu=cortex-m0 -mthumb -mfloat-abi=soft
else
$(error BOARD must be netduinoplus2 or microbit)
endif

CC := arm-none-eabi-gcc
CFLAGS := -std=c11 -Os -g -Wall -Wextra -Werror $(CPU) -ffunction-sections -fdata-sections \
	-I$(ROOT)/c-api/include -I. -I$(BUILD)
LDFLAGS := $(CPU) --specs=nano.specs --specs=nosys.specs -nostartfiles -L$(BUILD) -T link.ld \
	-Wl,--gc-sections -Wl,-z,noexecstack

all: $(BUILD)/pil.elf $(BUILD)/golden.elf

$(LIB): FORCE
	cd $(ROOT) && env -u RUSTFLAGS CARGO_ENCODED_RUSTFLAGS=-Ctarget-cpu=$(RUSTC_CPU) \
		$(CARGO) rustc -q --profile mcu -p ddpg-mcu-c --lib --crate-type staticlib --no-default-features \
		$(if $(PLANT),--features $(PLANT)) --target $(TRIPLE) \
		--target-dir $(abspath $(LIB_DIR))

$(BUILD)/memory.x:
	mkdir -p $(BUILD)
	cd $(ROOT) && $(CARGO) run -q -p deployment --example board -- memory-x $(BOARD) > $(abspath $@)

$(BUILD)/policy.c $(BUILD)/golden.c: $(POLICY) $(POLICY).golden
	mkdir -p $(BUILD)
	cd $(ROOT) && $(CARGO) run -q -p artifacts --example c-array -- $(abspath $(POLICY)) $(abspath $(BUILD))/policy
	cd $(ROOT) && $(CARGO) run -q -p artifacts --example c-array -- $(abspath $(POLICY)).golden $(abspath $(BUILD))/golden

$(BUILD)/pil.elf: pil.c board.c board.h link.ld $(BUILD)/memory.x $(LIB)
	$(CC) $(CFLAGS) -DBOOT_BUFFER=$(BOOT_BUFFER) pil.c board.c $(LIB) $(LDFLAGS) -o $@

$(BUILD)/golden.elf: golden.c board.c board.h link.ld $(BUILD)/memory.x $(BUILD)/policy.c $(BUILD)/golden.c $(LIB)
	$(CC) $(CFLAGS) golden.c board.c $(BUILD)/policy.c $(BUILD)/golden.c $(LIB) $(LDFLAGS) -o $@

clean:
	rm -rf $(BUILD)

FORCE:
.PHONY: all clean FORCE
