# The two set-up commands (README): `make demo` and `make test`. Python packages come from the
# hash-checked lock in requirements/ (installed by a pinned uv); every Rust build shares one
# target directory, runs in release and is --locked to Cargo.lock.
VENV ?= .venv
BIN := $(VENV)/bin
PYTHON ?= python3
UV_VERSION := 0.13.15
export CARGO_TARGET_DIR ?= $(CURDIR)/target
DEMO_OUT ?= out/demo
# locked: the versions of requirements/test.txt; bench: those plus the bench peers of
# requirements/bench.txt; latest: the newest that pyproject.toml allows.
RESOLVE ?= locked

UV := $(BIN)/uv
UV_FLAGS = --quiet --python $(BIN)/python
LOCK_FLAGS = --universal --python-version 3.11 --generate-hashes --upgrade --quiet

.PHONY: demo test test-latest lint develop bench fuzz lock docs FORCE

$(UV):
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check "uv==$(UV_VERSION)"

$(VENV)/.installed-locked: requirements/test.txt | $(UV)
	$(UV) pip install $(UV_FLAGS) --require-hashes -r requirements/test.txt
	touch $@

$(VENV)/.installed-latest: FORCE | $(UV)
	$(UV) pip install $(UV_FLAGS) --upgrade -r pyproject.toml --extra test --extra dev
	touch $@

$(VENV)/.installed-bench: requirements/bench.txt $(VENV)/.installed-locked
	$(UV) pip install $(UV_FLAGS) --require-hashes -r requirements/bench.txt
	touch $@

# Debian's PyKDL (python3-pykdl, for the dVRK adapter's frame tests) is linked into the venv
# where it is installed for the venv's Python ABI.
PYKDL_LINK = import pathlib, sysconfig; \
	so = pathlib.Path("/usr/lib/python3/dist-packages", "PyKDL." + sysconfig.get_config_var("SOABI") + ".so"); \
	link = pathlib.Path(sysconfig.get_paths()["platlib"], so.name); \
	so.exists() and not link.exists() and link.symlink_to(so)

develop: $(VENV)/.installed-$(RESOLVE)
	VIRTUAL_ENV=$(abspath $(VENV)) $(BIN)/maturin develop --release --locked
	$(BIN)/python -c '$(PYKDL_LINK)'

demo: develop
	$(BIN)/medic demo --out $(DEMO_OUT)

# Everything the repository ships is compiled: the extension, the core's tests, its criterion
# benches and the fuzz targets (checked only: running them needs nightly, `make fuzz`). The bench
# peers' smoke tests run on their own, verbosely, so the log names each peer that ran.
test: develop
	cargo test --release --locked -p medic-core
	cargo bench --no-run --locked -p medic-core
	cargo check --locked --manifest-path fuzz/Cargo.toml
	$(BIN)/python -m pytest -q --ignore=tests/test_bench_peers.py
	$(BIN)/python -m pytest -v tests/test_bench_peers.py

# The same tests against the newest releases of every Python dependency, in their own venv:
# how a new release's breakage is found on purpose. Refresh the lock with `make lock`.
test-latest:
	$(MAKE) test VENV=.venv-latest RESOLVE=latest

lock: | $(UV)
	$(UV) pip compile pyproject.toml --extra test --extra dev $(LOCK_FLAGS) -o requirements/test.txt
	$(UV) pip compile pyproject.toml --extra test --extra dev --extra bench $(LOCK_FLAGS) \
		-c requirements/test.txt -o requirements/bench.txt

# docs/experiments.md and docs/performance.md from the result files committed in docs/results/
# (a run's table.json and run.json, copied from `medic experiment --out`; bench/bench.json, copied
# from `make bench`'s out/bench.json).
docs: develop
	$(BIN)/python docs/make_experiments.py
	$(BIN)/python docs/make_performance.py

lint: develop
	cargo clippy --workspace --all-targets --release --locked -- -D warnings
	cargo fmt --all --check
	$(BIN)/ruff check python tests benchmarks examples scenes docs
	$(BIN)/ruff format --check python tests benchmarks examples scenes docs
	$(BIN)/python -m mypy.stubtest medic._core

# Benchmarks: `medic bench` (docs/performance.md's result file) and the scripts behind the
# README's other performance tables. The bench lock adds the peers (CHOLMOD through
# scikit-sparse, which builds against Debian's libsuitesparse-dev and libopenblas-dev; NVIDIA
# Newton's XPBD on warp's CPU back end) at the test lock's versions of the rest; `RESOLVE=bench
# make test` installs them too, and CI runs their smoke tests that way.
bench: develop $(VENV)/.installed-bench
	mkdir -p out && $(BIN)/medic bench --json out/bench.json
	$(BIN)/python benchmarks/solver_convergence.py
	$(BIN)/python benchmarks/jacobian.py
	$(BIN)/python benchmarks/raycast.py
	$(BIN)/python benchmarks/aps.py
	$(BIN)/python benchmarks/registration.py
	$(BIN)/python benchmarks/perception.py
	$(BIN)/python benchmarks/control_iteration.py
	$(BIN)/python benchmarks/solve_tolerance.py
	$(BIN)/python benchmarks/pause_penalty.py

# cargo fuzz (nightly toolchain, `cargo install cargo-fuzz`): each target of fuzz/ for
# FUZZ_SECONDS, growing its corpus in fuzz/corpus/<target> (its own target dir: the sanitizer
# flags would otherwise rebuild the shared one).
FUZZ_SECONDS ?= 120
FUZZ_TARGETS := tet_mesh objective controller
fuzz:
	for target in $(FUZZ_TARGETS); do \
		env -u CARGO_TARGET_DIR cargo +nightly fuzz run $$target -- -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 \
			|| exit 1; \
	done
