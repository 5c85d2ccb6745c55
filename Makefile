# `make demo` and `make test` do all the set-up on a fresh machine (venv, install, weights).
VENV    ?= .venv
PY      := $(VENV)/bin/python
PIP     := $(VENV)/bin/pip
STAMP   := $(VENV)/.tomato_nerf_installed
PYTEST_ARGS ?=

.PHONY: install demo test bench clean system-deps

# open3d (ns-export, point-cloud work) needs libusb at import time; fresh machines lack it.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  (apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || \
	   (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libusb-1.0-0 >/dev/null)) || \
	  echo "warning: could not install libusb-1.0-0; open3d-based commands will fail"; \
	fi

# The venv holds 8.4 GiB (torch's x86_64 build with its CUDA libraries, nerfstudio's dependencies): a disk with less
# than 10 GiB free gets one line saying so before pip's own OSError (one CI run met a full disk there).
$(STAMP): pyproject.toml constraints.txt
	@free_kb=$$(df -Pk . | awk 'NR==2 {print $$4}'); if [ "$${free_kb:-0}" -lt 10485760 ]; then \
	  echo "warning: $$((free_kb / 1048576)) GiB free on $$(df -P . | awk 'NR==2 {print $$6}'); the install needs about 9 GiB (torch with its CUDA libraries)" >&2; \
	fi
	test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints.txt torch==2.14.1 torchvision==0.29.1
	$(PIP) install -q -c constraints.txt -e ".[test,batch,worlds]"
	touch $(STAMP)

# The LPIPS AlexNet weights live in the project's own cache folder ($TOMATO_NERF_CACHE, default
# ~/.cache/tomato-nerf), outside the venv and never in torch's shared ~/.cache/torch: checked (built once) on every
# install, so a deleted or corrupt file is rebuilt here, not found missing in the middle of an evaluation.
install: system-deps $(STAMP)
	$(PY) -m tomato_nerf.metrics.fetch_weights

demo: install
	$(VENV)/bin/tomato-nerf demo

# pytest exits 5 when it collects no tests: a failure too (CI counts a run that tested nothing as a problem; a -k
# filter or path that matches nothing is a mistake in PYTEST_ARGS), with one line saying so.
test: install
	$(PY) -m pytest -q $(PYTEST_ARGS); rc=$$?; if [ $$rc -eq 5 ]; then echo "error: pytest collected no tests (check PYTEST_ARGS)" >&2; fi; exit $$rc

bench: install
	$(PY) -m benchmarks $(BENCH_ARGS)

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache
