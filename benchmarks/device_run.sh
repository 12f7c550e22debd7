#!/usr/bin/env bash
# The GPU measurement run on the device tool's machine (see ../shared/tools/gpu/README.md), as used for the
# BENCHMARKS.md `gpu` section. Three `run` calls on one warm machine:
#   1. carry [".gpu/a"]:             mkdir -p /tmp/parts && cp .gpu/a/part.00 /tmp/parts/
#   2. carry [".gpu/b", ".gpu/u"]:   cp .gpu/b/part.01 /tmp/parts/ && mkdir -p /tmp/parts/u && cp .gpu/u/*.whl /tmp/parts/u/
#   3. carry [".gpu/c", ".gpu/d", ".gpu/src", ".gpu/data"]:
#        mkdir -p .gpu/a .gpu/b .gpu/u && ln -sf /tmp/parts/part.00 .gpu/a/ && ln -sf /tmp/parts/part.01 .gpu/b/ \
#        && ln -sf /tmp/parts/u/*.whl .gpu/u/ && LIMIT=450 bash .gpu/d/run_gpu.sh   (this file, copied there)
# Carried paths do not stay on the machine between calls (only /tmp does), hence the copies. .gpu/u holds the
# usd-core wheel, .gpu/d the small pure-Python wheels (pygltflib and its dependencies) and this script,
# .gpu/src a `git archive HEAD`, .gpu/data a copy of ../shared/data's characters, meshes and bvh/misc.
set -uo pipefail
t0=$(date +%s)
bash .gpu/c/install-on-device || exit 3
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .gpu/u/*.whl .gpu/d/*.whl 2>&1 | tail -2
export PYTHONPATH=/tmp/site:$PWD/.gpu/src RIGWARP_DATA=$PWD/.gpu/data PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
cd .gpu/src
echo "install: $(( $(date +%s) - t0 )) s"
W="import sys,time; t=time.perf_counter(); from rigwarp.cli import main; r=main(['warmup','--device','cuda']); print('warmup wall', round(time.perf_counter()-t,2), 's rc', r)"
timeout 120 python3 -c "$W" 2>&1 | tee "$OUT/warmup_cold.log" | tail -8
timeout 60 python3 -c "$W" 2>&1 | tee "$OUT/warmup_warm.log" | tail -3
timeout 120 python3 -m pytest -q -p no:cacheprovider tests -k "cuda" 2>&1 | tee "$OUT/gpu_tests.log" | tail -8
timeout 120 python3 benchmarks/gpu_read_back_probe.py 2>&1 | grep -v "^Module" | tee "$OUT/read_back_probe.log" | tail -4
timeout $(( ${LIMIT:-560} - ($(date +%s) - t0) )) python3 benchmarks/bench_gpu.py --data "$RIGWARP_DATA" \
  --json "$OUT/gpu.json" --budget "${BUDGET:-150}" --stages-budget "${STAGES_BUDGET:-150}" --repeat 2 2>&1 | tee "$OUT/gpu_bench.log" | tail -30
echo "done: $(( $(date +%s) - t0 )) s"
