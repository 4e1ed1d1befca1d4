# ipmc-drive firmware (ATmega328P, Arduino Uno), its host test and simavr harness.
#   make        build/ipmc-drive.elf + .hex, prints avr-size
#   make test   host-compiled protocol test (gcc), runs it
#   make test-avr  the same test built for the ATmega328P, run under simavr
#   make sim    build/rigsim, the simavr harness (libsimavr)
#   make fil    the protocol-level firmware-in-the-loop test (test/fil.py) against rigsim
# Build for another strip rating (the board's resistors changed to match) with e.g.
# `make BUILD=build-2500 RATING_MV=2500` (its own BUILD dir: make does not see a flag
# change); outside 100..5000 mV the build fails. The hard limit is no longer a build
# flag: it is min(RATING_MV, the calibrated reach), reported in INFO.

BUILD   ?= build
MCU     := atmega328p
F_CPU   := 16000000UL

AVR_CC      ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE    ?= avr-size
RATING_MV   ?= 3000
AVR_CFLAGS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DRATING_MV=$(RATING_MV) -Os -std=gnu99 \
               -Wall -Wextra -Werror -ffunction-sections -fdata-sections $(EXTRA_CFLAGS)
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

HOST_CC     ?= gcc
HOST_CFLAGS := -O2 -std=c99 -Wall -Wextra -Werror -pedantic
SIM_CFLAGS  := -O2 -std=gnu99 -Wall -Wextra -Werror
SIM_PKG     := $(shell pkg-config --exists simavr 2>/dev/null && echo yes)
ifeq ($(SIM_PKG),yes)
SIM_INC  := $(shell pkg-config --cflags simavr)
SIM_LIBS := $(shell pkg-config --libs simavr) -lelf
else
SIM_INC  := -I/usr/include/simavr
SIM_LIBS := -lsimavr -lelf
endif

ELF := $(BUILD)/ipmc-drive.elf
HEX := $(BUILD)/ipmc-drive.hex
SRC := src/main.c src/protocol.c
HDR := src/protocol.h

.PHONY: all test test-avr sim fil clean
all: $(HEX)
	$(AVR_SIZE) $(ELF)

$(BUILD):
	mkdir -p $@

$(ELF): $(SRC) $(HDR) Makefile | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $@ $(SRC)

$(HEX): $(ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

test: $(BUILD)/vectors
	./$(BUILD)/vectors

$(BUILD)/vectors: test/vectors.c src/protocol.c $(HDR) Makefile | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) -Isrc -o $@ test/vectors.c src/protocol.c

# simavr prints the UART's lines; the test's last line is "N passed, 0 failed".
test-avr: $(BUILD)/vectors-avr.elf
	timeout 120 simavr -m $(MCU) -f 16000000 $< > $(BUILD)/vectors-avr.log 2>&1 || \
	  { cat $(BUILD)/vectors-avr.log; exit 1; }
	sed 's/\x1b\[[0-9;]*m//g' $(BUILD)/vectors-avr.log
	grep -Eq '[0-9]+ passed, 0 failed' $(BUILD)/vectors-avr.log

$(BUILD)/vectors-avr.elf: test/vectors.c src/protocol.c $(HDR) Makefile | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -Isrc -o $@ test/vectors.c src/protocol.c
	$(AVR_SIZE) $@

sim: $(BUILD)/rigsim

$(BUILD)/rigsim: sim/rigsim.c src/protocol.c $(HDR) Makefile | $(BUILD)
	$(HOST_CC) $(SIM_CFLAGS) $(SIM_INC) -Isrc -o $@ sim/rigsim.c src/protocol.c $(SIM_LIBS) -lm

# Starts rigsim once per scenario (real time: about two minutes); FIL_ARGS are
# passed on (e.g. FIL_ARGS=--only=basic,hang).
fil: $(HEX) $(BUILD)/rigsim
	python3 test/fil.py --elf $(ELF) --rigsim $(BUILD)/rigsim $(FIL_ARGS)

clean:
	rm -rf $(BUILD)
