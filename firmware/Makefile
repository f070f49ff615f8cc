# Demining Swarm robot firmware (Arduino Mega 2560): host tests, AVR ELFs (framed and legacy protocol),
# flash/RAM budget, and the simavr harness.   `make -C firmware all`
#
# Plain avr-g++ build over Debian's Arduino core (arduino-core-avr 1.8.7); no prototype generation needed,
# the sketch is ordinary C++.

BUILD        ?= build
HOST_CXX     ?= g++
HOST_CC      ?= gcc
HOST_FLAGS   := -std=c++17 -O2 -Wall -Wextra -Werror -Isrc -DFIRMWARE_TEST_DIR=\"$(CURDIR)/test\"

CORE_UNITS   := $(filter-out src/sketch/%,$(wildcard src/*.cpp))
TEST_SRCS    := $(filter-out test/parse_cli.cpp,$(wildcard test/*.cpp))
HEADERS      := $(wildcard src/*.h)

ARDUINO_AVR  ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR     := $(ARDUINO_AVR)/cores/arduino
VARIANT_DIR  := $(ARDUINO_AVR)/variants/mega
MCU          := atmega2560
F_CPU        := 16000000L
AVR_CXX      := avr-g++
AVR_CC       := avr-gcc
AVR_AR       := avr-gcc-ar
AVR_SIZE     := avr-size
# The Debian core 1.8.7 needs DECIMAL_DIG with this gcc-avr. A 256-byte RX buffer holds what arrives
# during the longest loop pass at 115200 baud.
AVR_COMMON   := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR \
                -DDECIMAL_DIG=__DECIMAL_DIG__ -DSERIAL_RX_BUFFER_SIZE=256 -Os -g -ffunction-sections -fdata-sections -flto \
                -I$(CORE_DIR) -I$(VARIANT_DIR)
AVR_CFLAGS   := $(AVR_COMMON) -std=gnu11
AVR_CXXFLAGS := $(AVR_COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -Wall
AVR_LDFLAGS  := -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C       := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP     := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S       := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJS    := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))

FW_SRCS      := $(CORE_UNITS) src/sketch/robot_sketch.cpp
ELF          := $(BUILD)/avr/robot.elf
ELF_LEGACY   := $(BUILD)/avr-legacy/robot-legacy.elf

# ATmega2560: 256 KiB flash less the 8 KiB bootloader; 8 KiB SRAM. Fail above 90 %.
FLASH_BYTES  := 253952
RAM_BYTES    := 8192
BUDGET_PCT   := 90

SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIMAVR_LIBS   := $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr) -lelf -lpthread -lm -lutil
HARNESS       := $(BUILD)/hil/hil_harness

PARSE_CLI     := $(BUILD)/parse_cli

.PHONY: all test host-tests elf size harness clean

all: test elf size harness $(PARSE_CLI)

test: $(BUILD)/host_tests
	$(BUILD)/host_tests --gtest_brief=1

host-tests: $(BUILD)/host_tests

$(BUILD)/host_tests: $(CORE_UNITS) $(TEST_SRCS) $(HEADERS) $(wildcard test/*.h) | $(BUILD)
	$(HOST_CXX) $(HOST_FLAGS) -o $@ $(CORE_UNITS) $(TEST_SRCS) -lgtest -lgtest_main -lpthread

# the firmware's parser as a filter, for the differential test against shared/robot_protocol.py
$(PARSE_CLI): $(CORE_UNITS) test/parse_cli.cpp $(HEADERS) | $(BUILD)
	$(HOST_CXX) $(HOST_FLAGS) -o $@ src/protocol.cpp test/parse_cli.cpp

elf: $(ELF) $(ELF_LEGACY)

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c Makefile
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp Makefile
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S Makefile
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_COMMON) -x assembler-with-cpp -c $< -o $@

$(BUILD)/core/libcore.a: $(CORE_OBJS)
	rm -f $@
	$(AVR_AR) rcs $@ $^

$(ELF): $(FW_SRCS) $(HEADERS) src/sketch/pins.h $(BUILD)/core/libcore.a
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) $(AVR_LDFLAGS) -Isrc -o $@ $(FW_SRCS) $(BUILD)/core/libcore.a -lm

$(ELF_LEGACY): $(FW_SRCS) $(HEADERS) src/sketch/pins.h $(BUILD)/core/libcore.a
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) $(AVR_LDFLAGS) -DDS_LEGACY_PROTOCOL=1 -Isrc -o $@ $(FW_SRCS) $(BUILD)/core/libcore.a -lm

size: $(ELF) $(ELF_LEGACY)
	@for elf in $(ELF) $(ELF_LEGACY); do \
	  $(AVR_SIZE) -A $$elf | awk -v elf=$$elf -v fl=$(FLASH_BYTES) -v rl=$(RAM_BYTES) -v pct=$(BUDGET_PCT) ' \
	    $$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	    END{flash=t+d; ram=d+b+n; \
	      printf "%s: flash %d / %d bytes (%.1f %%), RAM %d / %d bytes (%.1f %%)\n", elf, flash, fl, 100*flash/fl, ram, rl, 100*ram/rl; \
	      if (flash > fl*pct/100 || ram > rl*pct/100) { printf "%s: over the %d %% budget\n", elf, pct; exit 1 } }' || exit 1; \
	done

harness: $(HARNESS)

$(HARNESS): hil/harness.c hil/mini_json.c hil/mini_json.h | $(BUILD)
	@mkdir -p $(dir $@)
	$(HOST_CC) -std=gnu11 -O2 -Wall -Wextra $(SIMAVR_CFLAGS) -o $@ hil/harness.c hil/mini_json.c $(SIMAVR_LIBS)

$(BUILD):
	mkdir -p $(BUILD)

clean:
	rm -rf $(BUILD)
