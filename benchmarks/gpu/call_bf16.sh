# GPU call (one 10-minute command): bf16 block matmuls against fp32 (issue 12, item 2), before
# and after in the same call on one card: generator chunks/s at batch 256 and 4,096, the fused
# Can loop at the GPU preset (1 agent), and the action deviation on the shipped policies.
source benchmarks/gpu/setup.sh || exit 1
T0=$SECONDS
say() { echo "== $* ($((SECONDS - T0)) s)"; }
say generator
for b in 256 4096; do
  timeout 90 python3 benchmarks/generator_throughput.py --batch $b --repeats 20 --matmul-dtype=float32,bfloat16 \
    2>&1 | grep -v -i warp | tee $OUT/generator_precision_$b.txt | tail -8
done
say matmul precision
timeout 90 python3 benchmarks/matmul_precision.py --json=$OUT/matmul_precision_gpu.json 2>&1 | grep -v -i warp | tail -12
say train throughput
timeout ${TRAIN_TIMEOUT:-330} python3 benchmarks/train_throughput.py --env=can_mjx --preset=gpu --agents=1 \
  --matmul-dtype=float32,bfloat16 --eval-every=8000 --intervals=2 --eval-episodes=50 \
  --json=$OUT/train_precision_can.json 2>&1 | grep -v -i warp | tail -8
say done
