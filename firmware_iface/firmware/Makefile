# robotd reference MCU firmware (ATmega2560) and its host-side tests.
#   make firmware   build/robotd-fw.elf (real board) and build/robotd-fw-sim.elf (simavr plant)
#   make test       build and run the host codec test against the shared vectors
#   make harness    build/simavr-harness (UART0 of a simulated ATmega2560 on a pty)
#   make flash PORT=/dev/ttyACM0   upload robotd-fw.hex with avrdude (Arduino bootloader)
# Debian packages: gcc-avr avr-libc (firmware), gcc libcjson-dev (test),
#                  simavr libsimavr-dev libsimavrparts1 libelf-dev (harness).

BUILD   ?= build
VECTORS ?= ../vectors/protocol_v1.json
MCU      = atmega2560
F_CPU    = 16000000UL
AVR_CC  ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
HOST_CC ?= gcc
PORT    ?= /dev/ttyACM0

AVR_CFLAGS  = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu11 -Wall -Wextra -Werror \
              -ffunction-sections -fdata-sections
AVR_LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections -lm
HOST_CFLAGS = -std=gnu11 -O2 -Wall -Wextra -Werror

COMMON = src/main.c src/mcu.c src/proto.c src/hal_avr.c src/imu_avr.c
HEADERS = $(wildcard src/*.h)

.PHONY: all firmware test harness flash clean
all: firmware test harness

firmware: $(BUILD)/robotd-fw.elf $(BUILD)/robotd-fw-sim.elf

$(BUILD)/robotd-fw.elf: $(COMMON) src/motors_avr.c $(HEADERS) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -o $@ $(COMMON) src/motors_avr.c $(AVR_LDFLAGS)

$(BUILD)/robotd-fw-sim.elf: $(COMMON) src/motors_sim.c $(HEADERS) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -DROBOTD_SIM_PLANT -o $@ $(COMMON) src/motors_sim.c $(AVR_LDFLAGS)

$(BUILD)/robotd-fw.hex: $(BUILD)/robotd-fw.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/test_codec: test/test_codec.c src/proto.c src/proto.h | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ test/test_codec.c src/proto.c -lcjson -lm

test: $(BUILD)/test_codec
	$(BUILD)/test_codec $(VECTORS)

$(BUILD)/simavr-harness: sim/harness.c | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) -Wno-unused-parameter -I/usr/include/simavr -o $@ sim/harness.c \
		-lsimavr -lsimavrparts -lelf -lpthread

harness: $(BUILD)/simavr-harness

flash: $(BUILD)/robotd-fw.hex
	avrdude -p m2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
