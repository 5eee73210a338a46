# Builds flow_demo against a NanoFlowNet build made by nfc compile:
#   make -C examples/flow_demo BUILD=/abs/path/to/build NET=nanoflownet_s
BUILD ?= ../../build
NET ?= nanoflownet
NETU = $(shell echo $(NET) | tr a-z A-Z)
FRAME_H ?= 112
FRAME_W ?= 160
FLOW_H ?= 28
FLOW_W ?= 40
OUT ?= flow_demo

$(OUT): flow_demo.c $(BUILD)/$(NET).c
	$(CC) -std=c99 -Wall -Wextra -Werror -O2 $(EXTRA_CFLAGS) -I$(BUILD) \
	  -DNET=$(NET) -DNETU=$(NETU) -DNET_NAME='"$(NET)"' -DNET_HEADER='"$(NET).h"' \
	  -DFRAME_H=$(FRAME_H) -DFRAME_W=$(FRAME_W) -DFLOW_H=$(FLOW_H) -DFLOW_W=$(FLOW_W) \
	  -o $@ flow_demo.c $(BUILD)/$(NET).c $(BUILD)/runtime/nfc_exec.c \
	  $(BUILD)/runtime/host/nfc_host.c $(BUILD)/runtime/host/nfc_files.c \
	  $(BUILD)/runtime/host/nfc_io.c $(BUILD)/runtime/nfc_control.c -lm

.PHONY: clean
clean:
	rm -f $(OUT)
