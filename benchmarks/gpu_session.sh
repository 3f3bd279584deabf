#!/usr/bin/env bash
# How the committed GPU results were made, on a lent machine (the `device` tool) with torch but no
# warp-lang and no network. First, here: `bash ../shared/tools/warp-wheel-parts` (warp-lang repacked as a
# tar.xz in .devwheels/part00 and part01, its name and sha256 in .devwheels/WHEEL), and the small wheels
# the image lacks in .whl/ (roma, plyfile). Then back to back on one warm machine (idle ~30 s, it goes back):
#   1. carry [.devwheels/part00]:  mkdir -p /tmp/wp && cp .devwheels/part00 /tmp/wp/
#   2. carry [.devwheels/part01, .devwheels/WHEEL, .whl]:  QUATBATCH_COMMIT=<sha> bash benchmarks/gpu_session.sh start
#      installs, starts the CUDA tests then the default GPU benchmark in a session of their own (they outlive
#      the call's 10 minutes), waits for the tests and copies their log to $OUT
#   3. carry [.devwheels/WHEEL]:  bash benchmarks/gpu_session.sh collect
#      waits up to 9.5 minutes for the benchmark, then copies its report, JSON, plots and log to $OUT
# Both exit 75 while still running (call collect again). `test` and `bench` run one part in the foreground.
set -uo pipefail
phase=${1:?usage: gpu_session.sh test|bench|start|collect [extra benchmark args]}
shift
out=${OUT:-/tmp/out}
bg=/tmp/quatbatch-bench  # the background run's folder (outlives a call, not the machine)
mkdir -p "$out"
export PYTHONUNBUFFERED=1

# warp-lang from its carried parts (once per machine), then the project (torch is there)
read -r name sum < .devwheels/WHEEL
if [ ! -d /tmp/site/warp ]; then
    [ -f "/tmp/wp/$name" ] || cat /tmp/wp/part00 .devwheels/part01 > "/tmp/wp/$name" || exit 3
    echo "$sum  /tmp/wp/$name" | sha256sum -c - || exit 3
    mkdir -p /tmp/site && tar xJf "/tmp/wp/$name" -C /tmp/site || exit 4
    python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl || exit 4
fi
export PYTHONPATH=/tmp/site:${PYTHONPATH:-}
python3 -m pip install -q --no-index --no-deps --no-build-isolation -e . >/dev/null || exit 5

describe() {  # the device gets the tree without .git: the caller passes QUATBATCH_COMMIT
    nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv | tee "$out/gpu.txt"
    python3 -c "import torch, warp, quatbatch
print('torch', torch.__version__, 'warp', warp.__version__, torch.cuda.get_device_name())" | tee -a "$out/gpu.txt"
    echo "commit ${QUATBATCH_COMMIT:-unknown}" | tee -a "$out/gpu.txt"
}

wait_for() {  # until file $1 exists, at most $2 times 5 s
    for _ in $(seq 1 "$2"); do
        [ -f "$1" ] && return
        sleep 5
    done
}

case "$phase" in
test)  # every device-parametrised test's CUDA instance and the CUDA-only stream tests (no dask here)
    describe
    python3 -m pytest tests -q -k "cuda or mixed_devices" -p no:cacheprovider --ignore=tests/test_dask.py 2>&1 |
        tee "$out/cuda-tests.log"
    ;;
bench)
    describe
    python3 -m benchmarks --device cuda --no-progress --out "$out" "$@" 2>&1 | tee "$out/bench.log"
    ;;
start)
    describe
    rm -rf "$bg" && mkdir -p "$bg"
    cp "$out/gpu.txt" "$bg/"
    # setsid: a session of its own, so the chain outlives this call (the tool ends the call's processes);
    # the tests first, so the benchmark finds the GPU to itself (and Warp's kernel cache warm)
    export QUATBATCH_COMMIT=${QUATBATCH_COMMIT:-unknown}
    OUT=$bg/tests setsid bash -c "bash benchmarks/gpu_session.sh test > $bg/tests.out 2>&1; echo \$? > $bg/tests.exit;
        python3 -m benchmarks --device cuda --no-progress --out $bg $* > $bg/bench.log 2>&1; echo \$? > $bg/exit" \
        < /dev/null > /dev/null 2>&1 &
    wait_for "$bg/tests.exit" 110  # ~9 minutes
    cp "$bg/tests.out" "$out/cuda-tests.log"
    tail -n 30 "$bg/tests.out"
    [ -f "$bg/tests.exit" ] || { echo "the tests are still running"; exit 75; }
    exit "$(cat "$bg/tests.exit")"
    ;;
collect)
    wait_for "$bg/exit" 114  # 9.5 minutes
    tail -n 5 "$bg/bench.log"
    [ -f "$bg/exit" ] || { echo "the benchmark is still running: call collect again"; exit 75; }
    cp "$bg"/gpu-report.md "$bg"/gpu-results.json "$bg"/*.png "$bg"/bench.log "$bg"/gpu.txt "$out"/ 2>/dev/null
    [ -f "$out/cuda-tests.log" ] || cp "$bg/tests.out" "$out/cuda-tests.log"
    exit "$(cat "$bg/exit")"
    ;;
*)
    echo "unknown phase $phase" >&2
    exit 2
    ;;
esac
