# The Sec. 4.2 turning loop in C, with no Python: `make -C examples/c`, then
# `examples/c/turning_loop examples/c/sec42.params`. Built on the generated C bundle
# (generated/c: slipwmr_generated.c, the CasADi functions; slipwmr_step.c, the step API).
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror
GEN ?= ../../generated/c
OUT ?= .
SRC = turning_loop.c $(GEN)/slipwmr_step.c $(GEN)/slipwmr_generated.c

.PHONY: all run clean

all: $(OUT)/turning_loop

$(OUT)/turning_loop: $(SRC) $(GEN)/slipwmr_step.h $(GEN)/slipwmr_generated.h
	$(CC) $(CFLAGS) -I$(GEN) -o $@ $(SRC) -lm

run: $(OUT)/turning_loop
	$(OUT)/turning_loop sec42.params

clean:
	rm -f $(OUT)/turning_loop
