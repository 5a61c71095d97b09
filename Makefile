# The two commands of the README, plus helpers. Each target installs what is missing first.
BUILD ?= build
JOBS ?= $(shell nproc)

.PHONY: all deps configure build test test-asan fuzz demo bench format clean

all: build

deps:
	@scripts/install-deps

configure: deps
	@test -f $(BUILD)/build.ninja || cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release

build: configure
	@cmake --build $(BUILD) -j $(JOBS)

# Builds and runs the whole test suite.
test: build
	@ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

# The tests of the layers core..pipeline under AddressSanitizer + UndefinedBehaviorSanitizer, in
# build-asan/ (LibTorch and OpenCV are not instrumented; tests/sanitizers.supp names the leaks of
# theirs that LeakSanitizer is told to ignore).
SANITIZER_ENV = ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:detect_odr_violation=0 \
  LSAN_OPTIONS=suppressions=$(CURDIR)/tests/sanitizers.supp:print_suppressions=0 \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
# ASAN_TENSOR_LAYERS=OFF: core, data and eval only (what CI runs, to stay in its time budget).
ASAN_TENSOR_LAYERS ?= ON
test-asan: deps
	@cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=Release -DAIRTRACK_SANITIZE=ON \
	  -DAIRTRACK_SANITIZE_TENSOR_LAYERS=$(ASAN_TENSOR_LAYERS) >/dev/null
	@$(SANITIZER_ENV) cmake --build build-asan -j $(JOBS)
	@$(SANITIZER_ENV) ctest --test-dir build-asan --output-on-failure -j $(JOBS)

# Every fuzz target (fuzz/: libFuzzer + ASan + UBSan, clang) for FUZZ_SECONDS each, after its
# committed regression inputs; findings under build-fuzz/findings/.
FUZZ_SECONDS ?= 600
fuzz: deps
	@fuzz/run.sh $(FUZZ_SECONDS)

# The main job on its embedded default: a small synthetic dataset generated on the spot, then
# every stage of the paper, everything under runs/demo/. Builds the airtrack command only.
demo: configure
	@cmake --build $(BUILD) -j $(JOBS) --target airtrack
	@$(BUILD)/airtrack demo --out runs/demo --overwrite

# Every speed benchmark against its Python/OpenCV baseline; writes docs/BENCHMARKS.md.
bench: build
	@bench/run.sh

format:
	@clang-format -i $$(git ls-files '*.cpp' '*.hpp')

clean:
	rm -rf $(BUILD)
