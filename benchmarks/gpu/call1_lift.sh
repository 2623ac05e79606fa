# GPU call 1: install check, generator throughput, Lift base policies.
source benchmarks/gpu/setup.sh || exit 1
mkdir -p $OUT/policies
python3 benchmarks/generator_throughput.py --batch 256 --train-steps 50 2>&1 | grep -v -i warp | tee $OUT/generator_throughput.txt
python3 -m dlsrl_jax.pretrain --env=lift_mjx --generator=all --out=$OUT/pol --data-dir=/tmp/data --no-progress 2>&1 | grep -v -i warp | tee $OUT/pretrain_lift.log
tar -C $OUT/pol -cf $OUT/policies_lift.tar . && rm -rf $OUT/pol $OUT/policies
