# The force firmware for the Arduino Uno, and the simavr harness that runs it.
#
#   make                 build/force_daq.elf and .hex, build/force_sim
#   make flash PORT=/dev/ttyACM0    upload to an Uno over its bootloader
#
# Needs Debian's gcc-avr, avr-libc and arduino-core-avr (the Arduino AVR
# core, built here with avr-gcc, no Arduino IDE), libsimavr-dev for the
# harness and avrdude to flash: the top-level `make firmware` installs them.

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE := $(ARDUINO_AVR)/cores/arduino
VARIANT := $(ARDUINO_AVR)/variants/standard
BUILD ?= build
SKETCH := force_daq
PORT ?= /dev/ttyACM0

MCU := atmega328p
AVR_CC := avr-gcc
AVR_CXX := avr-g++
AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_UNO \
	-DARDUINO_ARCH_AVR -Os -g -flto -ffunction-sections -fdata-sections \
	-I$(CORE) -I$(VARIANT) -I$(SKETCH)
AVR_CFLAGS := $(AVR_FLAGS) -std=gnu11
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics
AVR_LDFLAGS := -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C := $(wildcard $(CORE)/*.c)
# WString.cpp of Debian's core does not build with Debian's avr-gcc 5.4
# (DECIMAL_DIG undeclared); the sketch uses no String.
CORE_CXX := $(filter-out %/WString.cpp,$(wildcard $(CORE)/*.cpp))
CORE_S := $(wildcard $(CORE)/*.S)
CORE_OBJ := $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))

.PHONY: all flash size clean
all: $(BUILD)/$(SKETCH).hex $(BUILD)/force_sim size

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -w -c $< -o $@

$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) $(AVR_CXXFLAGS) -w -c $< -o $@

$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_FLAGS) -x assembler-with-cpp -c $< -o $@

$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	avr-gcc-ar rcs $@ $^

# The sketch as the Arduino IDE compiles it: C++ with Arduino.h first.
$(BUILD)/$(SKETCH).cpp: $(SKETCH)/$(SKETCH).ino
	@mkdir -p $(@D)
	{ echo '#include <Arduino.h>'; echo '#line 1 "$(SKETCH).ino"'; cat $<; } > $@

$(BUILD)/$(SKETCH).o: $(BUILD)/$(SKETCH).cpp $(SKETCH)/force_protocol.h
	$(AVR_CXX) $(AVR_CXXFLAGS) -Wall -Wextra -Werror -c $< -o $@

$(BUILD)/$(SKETCH).elf: $(BUILD)/$(SKETCH).o $(BUILD)/core.a
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $< $(BUILD)/core.a -lm

$(BUILD)/$(SKETCH).hex: $(BUILD)/$(SKETCH).elf
	avr-objcopy -O ihex -R .eeprom $< $@

size: $(BUILD)/$(SKETCH).elf
	avr-size -C --mcu=$(MCU) $<

# Linked against Debian's shared libsimavr (its pkg-config file asks for
# libelf-dev, which the shared library does not need).
$(BUILD)/force_sim: sim/force_sim.c
	@mkdir -p $(@D)
	$(CC) -O2 -Wall -Wextra -Werror -I/usr/include/simavr $< -o $@ -lsimavr -lm

# The Uno's bootloader (optiboot) takes 115200 baud; -D keeps it.
flash: $(BUILD)/$(SKETCH).hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
