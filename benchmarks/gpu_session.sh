#!/usr/bin/env bash
# One lent-GPU call per stage; every log lands under $OUT. Usage on the device machine:
#   bash benchmarks/gpu_session.sh A    # ceilings, dynamics, step, sim, detect, memory (< 9.5 min)
#   bash benchmarks/gpu_session.sh B    # the full-size tuning run (4096 x 10 s x 500 Hz x 100 iters)
#   bash benchmarks/gpu_session.sh C    # dynamics, 4096 x 10 s sim, step only (about 5 min)
# run's carry: [".whl", ".gpu"] (wheels and the trimmed pinocchio site, see gpu_env.sh).
# A stage ends by BUDGET seconds (default 570) after the script starts: each step runs under
# min(its own limit, what is left), so the call returns inside run's 600 s with every log.
# SMOKE=1 runs every step at toy sizes (a local check of the script, on CPU, in a few minutes).
# GPU_ENV=file sources that instead of gpu_env.sh (a machine whose Python the cp312 wheels don't fit).
set -o pipefail
START=$SECONDS
BUDGET=${BUDGET:-570}
. "${GPU_ENV:-benchmarks/gpu_env.sh}" || exit 1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
stage=${1:-A}
export PYTHONUNBUFFERED=1      # every line reaches the log at once: a run cut off by its limit still reports
run() {
  local name=$1 lim=$2 left rc; shift 2
  left=$((BUDGET - (SECONDS - START)))
  if [ "$left" -lt 20 ]; then echo "=== $name skipped: ${left} s of the stage's ${BUDGET} s left"; return; fi
  [ "$lim" -gt "$left" ] && lim=$left
  echo "=== $name (t=$((SECONDS - START)) s, limit $lim s): $*"
  timeout "$lim" "$@" 2>&1 | grep --line-buffered -v "Failed to import" | tee "$OUT/$name.log"
  rc=${PIPESTATUS[0]}
  echo "=== $name rc=$rc$([ "$rc" = 124 ] && echo ' (cut off at its limit)') (t=$((SECONDS - START)) s)"
}
if [ -n "${SMOKE:-}" ]; then   # toy sizes: the script's plumbing, not figures
  DYN="--quick --no-latency"; STEP="--calls 200 --cpu-batch 64 --gpu-batch 256"
  SIM1="--batches 16 --duration 0.1"; SIM10="--batches 16 --duration 0.2"
  DET="--batch 4 --reps 1 --duration 0.5 --loop-rows 50"; MEM="--repeats 1"
  TUNE="--scenarios 8 --duration 0.5 --rate 125 --iters 2 --resync 1"; N=1024
else
  DYN="--quick"; STEP="--quick"
  SIM1="--batches 1024 8192 65536 --duration 1"; SIM10="--batches 4096 --duration 10"
  DET="--batch 1024 --reps 3 --duration 10 --loop-rows 500"; MEM="--repeats 3"
  TUNE=""; N=$((1 << 28))
fi
if [ "$stage" = A ]; then
  run ceilings 45 python3 - "$N" <<'PY'
import sys, time, jax, jax.numpy as jnp
n = int(sys.argv[1])
x = jax.random.normal(jax.random.key(0), (n,), jnp.float32)       # 1 GiB on the GPU
cp = jax.jit(lambda a: a * 1.0000001); cp(x).block_until_ready()
ts = []
for _ in range(20):
    t = time.perf_counter(); cp(x).block_until_ready(); ts.append(time.perf_counter() - t)
ts.sort(); print(f"copy: {2 * x.nbytes / ts[10] / 1e12:.2f} TB/s (read+write, median of 20)", flush=True)
k = 8192 if n > 1 << 20 else 512
a = jax.random.normal(jax.random.key(1), (k, k), jnp.float32)
mm = jax.jit(lambda a: jnp.dot(a, a, precision="highest")); mm(a).block_until_ready()
ts = []
for _ in range(10):
    t = time.perf_counter(); mm(a).block_until_ready(); ts.append(time.perf_counter() - t)
ts.sort(); print(f"matmul {k}^3 f32 precision=highest: {2 * k**3 / ts[5] / 1e12:.1f} TFLOP/s", flush=True)
PY
  run bench_dynamics 130 python3 benchmarks/bench_dynamics.py $DYN
  run bench_step 150 python3 benchmarks/bench_step.py $STEP
  run bench_sim_1s 140 python3 benchmarks/bench_sim.py $SIM1
  run bench_memory 60 python3 benchmarks/bench_memory.py $MEM
  run bench_detect 100 python3 benchmarks/bench_detect.py $DET
  run bench_sim_10s 90 python3 benchmarks/bench_sim.py $SIM10
fi
if [ "$stage" = C ]; then       # the short version for a nearly spent lease (about 5 min)
  run bench_dynamics 100 python3 benchmarks/bench_dynamics.py $DYN
  run bench_sim_10s 150 python3 benchmarks/bench_sim.py $SIM10
  run bench_step 80 python3 benchmarks/bench_step.py $STEP
fi
if [ "$stage" = B ]; then
  run bench_tune 570 python3 benchmarks/bench_tune.py $TUNE --json "$OUT/bench_tune.json"
fi
echo "=== summary, stage $stage ($((SECONDS - START)) s)"
for f in "$OUT"/*.log; do
  [ -f "$f" ] || continue
  echo "--- $(basename "$f" .log)"
  grep -E '^(\||copy:|matmul|bench_sim: horizon|mjx |mujoco|urhrc |stateful|split scan /|# |  "(total_s|rollout_s|first_replay|replays_s|replay_row|loss_|under_10))' "$f" | grep -v -- '---|' | awk '!seen[$0]++' | cut -c1-200
done
