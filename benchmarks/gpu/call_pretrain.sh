# GPU call: the six shipped base policies (3 tasks x 2 generators), one process per task
# on the one GPU, plus the generator throughput benchmark.
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.28
for env in lift_mjx can_mjx square_mjx; do
  timeout 480 python3 -m dlsrl_jax.pretrain --env=$env --generator=all --out=$OUT/pol \
     --data-dir=/tmp/data --no-progress > $OUT/pretrain_$env.log 2>&1 &
done
sleep 5
XLA_PYTHON_CLIENT_MEM_FRACTION=0.1 python3 benchmarks/generator_throughput.py --batch 256 --train-steps 50 2>&1 | grep -v -i warp > $OUT/generator_throughput.txt
wait
cat $OUT/generator_throughput.txt
for env in lift_mjx can_mjx square_mjx; do echo "== $env"; grep -v -i warp $OUT/pretrain_$env.log | tail -25; done
tar -C $OUT/pol -cf $OUT/policies.tar . && rm -rf $OUT/pol
ls -la $OUT
