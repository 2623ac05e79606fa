# GPU call (one 10-minute command): env control steps/s of each task at batch 1,024 / 4,096 /
# 16,384 beside raw mjx.step of the same model (issue 12, item 1). The three tasks run as three
# processes sharing the card, because compilation (CPU-bound, minutes per batch size for the
# contact-heavy scenes) dominates; each writes its JSON after every row, so a process cut off
# by its time limit still returns the batch sizes it finished.
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
T=${BENCH_TIMEOUT:-540}
for env in ${ENVS:-lift_mjx can_mjx square_mjx}; do
  timeout $T python3 benchmarks/env_throughput.py --envs=$env --batch-sizes=${BATCHES:-1024,4096,16384} \
    --steps=20 --repeats=2 --classic-steps=50 --out=$OUT/env_throughput_$env.json \
    > $OUT/env_throughput_$env.log 2>&1 &
done
wait
for f in $OUT/env_throughput_*.log; do grep -v -i warp $f | tail -6; done
