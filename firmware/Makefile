# The reference firmware and its deliberately buggy variants (docs/firmware.md), for SDCC.
SDCC ?= sdcc
CFLAGS := -mmcs51 --model-small --std-sdcc11
OUT ?= build
VARIANTS := short_wait mode1 step_ranging phase_order

.PHONY: all variants clean
all: $(OUT)/sonar.ihx $(OUT)/sonar_auto.ihx variants
variants: $(foreach v,$(VARIANTS),$(OUT)/sonar_$(v).ihx)

$(OUT)/sonar.ihx: sonar.c
	@mkdir -p $(OUT)/ref
	$(SDCC) $(CFLAGS) -o $(OUT)/ref/ $< && cp $(OUT)/ref/sonar.ihx $@

# sweeps once after boot without the base station's 'S' (real-time mode, docs/firmware.md)
$(OUT)/sonar_auto.ihx: sonar.c
	@mkdir -p $(OUT)/auto
	$(SDCC) $(CFLAGS) -DAUTO_SWEEP -o $(OUT)/auto/ $< && cp $(OUT)/auto/sonar.ihx $@

$(OUT)/sonar_%.ihx: sonar.c
	@mkdir -p $(OUT)/$*
	$(SDCC) $(CFLAGS) -DBUG_$(shell echo $* | tr a-z A-Z) -o $(OUT)/$*/ $< && cp $(OUT)/$*/sonar.ihx $@

clean:
	rm -rf $(OUT)
