# Scalpel firmware: portable core (src/core), MSP430F5528 board layer (src/board),
# Linux emulator (host) and cmocka unit tests (tests).
#   make test      build the core with -Werror and run the unit tests
#   make emulator  build build/scalpel-emu
#   make target    build the MSP430 image (needs msp430-elf-gcc and TINYUSB_DIR)

CC      ?= cc
BUILD   := build
CSTD    := -std=c99
WARN    := -Wall -Wextra -Werror -Wshadow -Wstrict-prototypes -Wmissing-prototypes
CFLAGS  ?= -O2 -g
CORE_DIR := src/core
CORE_SRC := $(wildcard $(CORE_DIR)/*.c)
CORE_HDR := $(wildcard $(CORE_DIR)/*.h)
HOST_SRC := $(wildcard host/*.c)
HOST_HDR := $(wildcard host/*.h)
TEST_SRC := $(wildcard tests/test_*.c)
TESTS    := $(patsubst tests/%.c,$(BUILD)/tests/%,$(TEST_SRC))

.PHONY: all test emulator target clean

all: test emulator

$(BUILD)/tests/%: tests/%.c $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(dir $@)
	$(CC) $(CSTD) $(WARN) -Wno-missing-prototypes $(CFLAGS) -I$(CORE_DIR) $< $(CORE_SRC) -lcmocka -o $@

test: $(TESTS)
	@set -e; for t in $(TESTS); do echo "== $$t"; $$t; done

$(BUILD)/scalpel-emu: $(HOST_SRC) $(HOST_HDR) $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CSTD) $(WARN) $(CFLAGS) -I$(CORE_DIR) -Ihost $(HOST_SRC) $(CORE_SRC) -lm -o $@

emulator: $(BUILD)/scalpel-emu

# --- MSP430F5528 target -------------------------------------------------------------
MSP430_CC  ?= msp430-elf-gcc
MSP430_SUPPORT ?=            # directory with msp430f5528.ld and msp430.h (TI support files)
TINYUSB_DIR ?=               # checkout of https://github.com/hathach/tinyusb
TARGET_CFLAGS := $(CSTD) $(WARN) -mmcu=msp430f5528 -mlarge -Os -ffunction-sections \
                 -fdata-sections -DCFG_TUSB_MCU=OPT_MCU_MSP430x5xx -I$(CORE_DIR) -Isrc/board
TUSB_SRC = $(TINYUSB_DIR)/src/tusb.c $(TINYUSB_DIR)/src/common/tusb_fifo.c \
           $(TINYUSB_DIR)/src/device/usbd.c $(TINYUSB_DIR)/src/device/usbd_control.c \
           $(TINYUSB_DIR)/src/class/cdc/cdc_device.c \
           $(TINYUSB_DIR)/src/portable/ti/msp430x5xx/dcd_msp430x5xx.c

target:
	@if ! command -v $(MSP430_CC) >/dev/null 2>&1; then \
	  echo "make target: $(MSP430_CC) is missing; the MSP430F5528 image is not built" \
	       "(install TI's MSP430-GCC and set TINYUSB_DIR to build it)."; \
	  exit 0; \
	fi; \
	if [ -z "$(TINYUSB_DIR)" ] || [ ! -f "$(TINYUSB_DIR)/src/tusb.c" ]; then \
	  echo "make target: set TINYUSB_DIR to a tinyusb checkout (src/tusb.c not found)"; \
	  exit 1; \
	fi; \
	mkdir -p $(BUILD)/msp430 && \
	$(MSP430_CC) $(TARGET_CFLAGS) $(if $(MSP430_SUPPORT),-I$(MSP430_SUPPORT) -L$(MSP430_SUPPORT)) \
	  -I$(TINYUSB_DIR)/src $(wildcard src/board/*.c) $(CORE_SRC) $(TUSB_SRC) \
	  -Wl,--gc-sections -o $(BUILD)/msp430/scalpel.elf && \
	echo "built $(BUILD)/msp430/scalpel.elf"

clean:
	rm -rf $(BUILD)
