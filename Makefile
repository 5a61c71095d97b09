# The two commands of the README, plus helpers. Each target installs what is missing first.
BUILD ?= build
JOBS ?= $(shell nproc)

.PHONY: all deps configure build test demo bench format clean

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
