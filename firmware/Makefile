# RhoMorph firmware: AVR builds (ATmega328P @ 16 MHz) with the size check, and host builds
# of the same core for the tests.   make [all|avr|host|flash-gateway|flash-module|clean]
CORE := core/rm_proto.c core/rm_gateway.c core/rm_module.c
INC := -Iinclude -Icore
BUILD ?= build

AVR_CC := avr-gcc
AVR_SIZE := avr-size
MCU := atmega328p
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=16000000UL -Os -std=gnu99 -Wall -Wextra -Werror \
  -ffunction-sections -fdata-sections -flto $(INC) -Iavr
AVR_LDFLAGS := -Wl,--gc-sections -flto
# 2 KB RAM, 32 KB flash less the 2 KB bootloader (a Nano with the Optiboot 0.5 KB
# bootloader has more, the stock one has 2 KB)
RAM_BYTES := 2048
FLASH_BYTES := 30720
RAM_MAX_PCT := 85
FLASH_MAX_PCT := 95

HOST_CC ?= cc
HOST_CFLAGS := -O2 -g -std=c99 -Wall -Wextra -Werror -D_DEFAULT_SOURCE $(INC) -fPIC

.PHONY: all avr host clean flash-gateway flash-module
.PRECIOUS: $(BUILD)/avr/%.elf
all: avr host

avr: $(BUILD)/avr/gateway.hex $(BUILD)/avr/module.hex
host: $(BUILD)/host/librmcore.so $(BUILD)/host/gateway_host $(BUILD)/host/simavr_gateway

$(BUILD)/avr/%.elf: avr/%_main.c avr/hal_avr.c $(CORE) include/*.h core/*.h avr/hal.h Makefile size_check.sh
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $@ avr/$*_main.c avr/hal_avr.c $(CORE)
	@./size_check.sh $(AVR_SIZE) $@ $(RAM_BYTES) $(FLASH_BYTES) $(RAM_MAX_PCT) $(FLASH_MAX_PCT) || { rm -f $@; exit 1; }

$(BUILD)/avr/%.hex: $(BUILD)/avr/%.elf
	avr-objcopy -O ihex -R .eeprom $< $@

$(BUILD)/host/librmcore.so: $(CORE) host/rm_host_api.c include/*.h core/*.h Makefile
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -shared -o $@ $(CORE) host/rm_host_api.c

$(BUILD)/host/gateway_host: host/gateway_host.c $(CORE) include/*.h core/*.h Makefile
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ host/gateway_host.c $(CORE) -lutil

# the AVR gateway binary in simavr, UART on a pty, a stub nRF24L01+ on its SPI (libsimavr-dev)
$(BUILD)/host/simavr_gateway: host/simavr_gateway.c Makefile
	@mkdir -p $(@D)
	$(HOST_CC) -O2 -g -Wall -Wextra -Werror -I/usr/include/simavr -I/usr/include/simavr/parts -o $@ $< \
	  -lsimavrparts -lsimavr -lpthread -lutil

# flashing (README): the Nano's bootloader at 115200 (Optiboot) or 57600 ("old bootloader")
PORT ?= /dev/ttyUSB0
UPLOAD_BAUD ?= 115200
flash-gateway: $(BUILD)/avr/gateway.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$<:i
flash-module: $(BUILD)/avr/module.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
