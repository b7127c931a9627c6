# Scalpel firmware: portable core (src/core), MSP430F5528 board layer (src/board),
# Linux emulator (host) and cmocka unit tests (tests).
#   make test      build the core with -Werror and run the unit tests
#   make emulator  build build/scalpel-emu
#   make target    build the MSP430 image (needs msp430-elf-gcc and TINYUSB_DIR)
#   make core-msp430  compile the core for the MSP430 (16-bit int) with clang, warnings as errors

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

.PHONY: all test emulator target core-msp430 clean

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
MSP430_CC      ?= msp430-elf-gcc
MSP430_SUPPORT ?=   # TI's support files (msp430f5528.ld, msp430.h), if not in the toolchain
TINYUSB_DIR    ?=   # a checkout of https://github.com/hathach/tinyusb (not copied here)
TARGET_DIR     := $(BUILD)/msp430
TARGET_ARCH    := -mmcu=msp430f5528 -mlarge -Os -ffunction-sections -fdata-sections \
                  $(if $(MSP430_SUPPORT),-I$(MSP430_SUPPORT))
TARGET_INC     := -I$(CORE_DIR) -Isrc/board -I$(TINYUSB_DIR)/src   # tusb_config.h sets the MCU
TUSB_SRC        = $(addprefix $(TINYUSB_DIR)/src/,tusb.c common/tusb_fifo.c device/usbd.c \
                  device/usbd_control.c class/cdc/cdc_device.c \
                  portable/ti/msp430x5xx/dcd_msp430x5xx.c)
OWN_OBJ         = $(patsubst %.c,$(TARGET_DIR)/%.o,$(CORE_SRC) $(wildcard src/board/*.c))
TUSB_OBJ        = $(patsubst $(TINYUSB_DIR)/%.c,$(TARGET_DIR)/tinyusb/%.o,$(TUSB_SRC))

target:
	@if ! command -v $(MSP430_CC) >/dev/null 2>&1; then \
	  echo "make target: $(MSP430_CC) is missing; the MSP430F5528 image is not built" \
	       "(install TI's MSP430-GCC and set TINYUSB_DIR to build it)."; \
	elif [ -z "$(TINYUSB_DIR)" ] || [ ! -f "$(TINYUSB_DIR)/src/tusb.c" ]; then \
	  echo "make target: set TINYUSB_DIR to a tinyusb checkout (src/tusb.c not found)"; \
	  exit 1; \
	else \
	  $(MAKE) --no-print-directory $(TARGET_DIR)/scalpel.elf; \
	fi

# the core: strict C99, warnings as errors; the board layer: the same warnings, GNU C99
# because TI's msp430.h and the intrinsics need GNU extensions; tinyusb: its own code,
# warnings not fatal
$(TARGET_DIR)/src/core/%.o: src/core/%.c $(CORE_HDR)
	@mkdir -p $(dir $@)
	$(MSP430_CC) $(CSTD) $(WARN) $(TARGET_ARCH) $(TARGET_INC) -c $< -o $@

$(TARGET_DIR)/src/board/%.o: src/board/%.c $(CORE_HDR) $(wildcard src/board/*.h)
	@mkdir -p $(dir $@)
	$(MSP430_CC) -std=gnu99 $(WARN) $(TARGET_ARCH) $(TARGET_INC) -c $< -o $@

$(TARGET_DIR)/tinyusb/%.o: $(TINYUSB_DIR)/%.c
	@mkdir -p $(dir $@)
	$(MSP430_CC) -std=gnu99 -Wall $(TARGET_ARCH) $(TARGET_INC) -c $< -o $@

$(TARGET_DIR)/scalpel.elf: $(OWN_OBJ) $(TUSB_OBJ)
	$(MSP430_CC) $(TARGET_ARCH) $(if $(MSP430_SUPPORT),-L$(MSP430_SUPPORT)) \
	  -Wl,--gc-sections $^ -o $@
	@echo "built $@"

# --- the core for the MSP430 with Debian's clang and newlib headers -----------------
# The board layer needs TI's headers, so only the core is built; a 16-bit int is what this
# catches: code that assumes 32 bits fails on a conversion warning (the test command runs it).
CLANG          ?= clang
NEWLIB_INCLUDE ?= /usr/include/newlib
MSP430_CORE    := $(BUILD)/msp430-core
MSP430_CFLAGS  := --target=msp430 -ffreestanding -isystem $(NEWLIB_INCLUDE) -Os $(CSTD) \
                  $(WARN) -Wconversion -Wsign-conversion
MSP430_CORE_OBJ = $(patsubst $(CORE_DIR)/%.c,$(MSP430_CORE)/%.o,$(CORE_SRC))

$(MSP430_CORE)/%.o: $(CORE_DIR)/%.c $(CORE_HDR)
	@mkdir -p $(dir $@)
	$(CLANG) $(MSP430_CFLAGS) -I$(CORE_DIR) -c $< -o $@

core-msp430: $(MSP430_CORE_OBJ)

clean:
	rm -rf $(BUILD)
