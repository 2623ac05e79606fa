# GPU call: Can and Square base policies (diffusion and flow), one process per policy on
# the one GPU, at the recipe's full (GPU) budget. Returns policies.tar and the logs.
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.2
T=${PRETRAIN_TIMEOUT:-510}
# Can: the original (GPU) recipe of configs/pretrain.py's comment.
CAN="--batch-size=256 --steps=20000 --warmup-steps=500 --probe-first=250 --probe-every=2000 --eval-episodes=200"
for gen in diffusion flow; do
  timeout $T python3 -m dlsrl_jax.pretrain --env=can_mjx --generator=$gen $CAN --out=$OUT/pol \
     --data-dir=/tmp/data_can_$gen --save-every=2000 --no-progress > $OUT/pretrain_can_mjx_$gen.log 2>&1 &
  timeout $T python3 -m dlsrl_jax.pretrain --env=square_mjx --generator=$gen --out=$OUT/pol \
     --data-dir=/tmp/data_square_$gen --save-every=2000 --no-progress > $OUT/pretrain_square_mjx_$gen.log 2>&1 &
done
wait
for f in $OUT/pretrain_*.log; do echo "== $f"; grep -v -i warp $f | tail -20; done
tar -C $OUT/pol -cf $OUT/policies.tar . && rm -rf $OUT/pol
ls -la $OUT
