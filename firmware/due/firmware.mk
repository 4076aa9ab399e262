# Arduino DUE firmware (ATSAM3X8E, Cortex-M3, no FPU).  Included by the top Makefile.
#   make firmware            build/firmware/exo_due.{elf,bin,map} (1 kHz) and exo_due_200hz.* (thesis rate)
#   make flash PORT=/dev/ttyACM0 [FW=exo_due]   erase + write + boot from flash with bossac
# The control step is firmware/control compiled from firmware/control/sources.txt, the list
# the controller FMUs compile; without that file the board code builds alone (arming refused).
FW_CC      ?= arm-none-eabi-gcc
FW_OBJCOPY ?= arm-none-eabi-objcopy
FW_SIZE    ?= arm-none-eabi-size
FW_OUT     := build/firmware
FW_DIR     := firmware/due
CTL_DIR    := firmware/control
CTL_LIST   := $(CTL_DIR)/sources.txt

# sources.txt: one C file a line (relative to firmware/control or to the repository), # comments.
CTL_SRCS   := $(if $(wildcard $(CTL_LIST)),$(shell sed -e 's/\#.*//' -e '/^[[:space:]]*$$/d' $(CTL_LIST) | \
                while read -r f; do if [ -f "$(CTL_DIR)/$$f" ]; then echo "$(CTL_DIR)/$$f"; else echo "$$f"; fi; done))
BOARD_SRCS := $(addprefix $(FW_DIR)/,startup.c main.c due_board.c due_sensors.c due_escon.c \
                due_usart.c due_protocol.c due_safety.c)
GLUE_SRC   := $(if $(CTL_SRCS),$(FW_DIR)/due_control.c,$(FW_DIR)/due_control_none.c)
FW_SRCS    := $(BOARD_SRCS) $(GLUE_SRC) $(CTL_SRCS)

FW_ARCH    := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft
# Gain-set tables: C headers generated from firmware/control/gainsets/*.toml by codegen.gains,
# the same the controller FMUs include.
GEN_CTL    := build/gen/control
FW_PYTHON  := $(if $(wildcard .venv/bin/python),.venv/bin/python,python3)
FW_GEN     := $(if $(CTL_SRCS),$(GEN_CTL)/gainsets_all.h)

FW_CFLAGS  := $(FW_ARCH) -std=c99 -O2 -g -Wall -Wextra -Werror -Wdouble-promotion -Wshadow \
              -ffunction-sections -fdata-sections -fno-common -ffp-contract=off \
              -I$(FW_DIR) -I$(CTL_DIR) -I$(GEN_CTL) $(FW_EXTRA_CFLAGS)
FW_LDFLAGS := $(FW_ARCH) -nostartfiles --specs=nano.specs -T$(FW_DIR)/due.ld -Wl,--gc-sections
FW_LIBS    := -lm -lc -lgcc -lnosys

.PHONY: firmware firmware-build flash
firmware: setup
	@$(MAKE) --no-print-directory firmware-build

# The build alone (no set-up), as the tests run it.
firmware-build: $(FW_OUT)/exo_due.bin $(FW_OUT)/exo_due_200hz.bin
	@bash $(FW_DIR)/size_report.sh $(FW_SIZE) $(FW_OUT)/exo_due.elf $(FW_OUT)/exo_due_200hz.elf

$(GEN_CTL)/gainsets_all.h: $(wildcard $(CTL_DIR)/gainsets/*.toml) codegen/gains.py
	$(FW_PYTHON) -m codegen.gains --out $(GEN_CTL)

$(FW_OUT)/exo_due.elf: $(FW_GEN) $(FW_SRCS) $(wildcard $(FW_DIR)/*.h $(CTL_DIR)/*.h $(CTL_DIR)/*/*.h) $(FW_DIR)/due.ld $(wildcard $(CTL_LIST)) $(FW_DIR)/firmware.mk
	@mkdir -p $(FW_OUT)
	$(FW_CC) $(FW_CFLAGS) -DDUE_CONTROL_HZ=1000u $(FW_LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(FW_SRCS) $(FW_LIBS)

$(FW_OUT)/exo_due_200hz.elf: $(FW_GEN) $(FW_SRCS) $(wildcard $(FW_DIR)/*.h $(CTL_DIR)/*.h $(CTL_DIR)/*/*.h) $(FW_DIR)/due.ld $(wildcard $(CTL_LIST)) $(FW_DIR)/firmware.mk
	@mkdir -p $(FW_OUT)
	$(FW_CC) $(FW_CFLAGS) -DDUE_CONTROL_HZ=200u $(FW_LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(FW_SRCS) $(FW_LIBS)

$(FW_OUT)/%.bin: $(FW_OUT)/%.elf
	$(FW_OBJCOPY) -O binary $< $@

# The programming port: opening it at 1200 baud makes the DUE's ATmega16U2 erase the
# SAM3X and start its SAM-BA boot loader; bossac then writes (-e -w), verifies (-v),
# selects boot from flash (-b) and resets (-R).
FW ?= exo_due
flash: $(FW_OUT)/$(FW).bin
	@test -n "$(PORT)" || { echo "make flash: give the programming port, e.g. make flash PORT=/dev/ttyACM0" >&2; exit 2; }
	stty -F $(PORT) 1200 && sleep 1
	bossac --port=$(notdir $(PORT)) -U false -e -w -v -b $< -R
