# GPU call (one command of about 8 minutes): the two Square items of issue 9 side by side on the
# card: square_mjx_diffusion retrained towards its 10-35 % band (as call_policies6.sh with
# ENVS=square_mjx GENS=diffusion) and the noise-sensitivity row of the shipped square_mjx_flow
# (as call_noise.sh with POLICIES=square_mjx:flow; its JSON is written after every scale).
# Sized for a session with less than 10 minutes of device time left.
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
T=${PRETRAIN_TIMEOUT:-480}; MAX_TRAIN=${MAX_TRAIN:-400}; NT=${NOISE_TIMEOUT:-470}
timeout $T python3 -m dlsrl_jax.pretrain --env=square_mjx --generator=diffusion --out=$OUT/pol \
  --data-dir=/tmp/data_square_mjx_diffusion --save-every=2000 --max-train-seconds=$MAX_TRAIN \
  --no-progress > $OUT/pretrain_square_mjx_diffusion.log 2>&1 &
timeout $NT python3 benchmarks/noise_sensitivity.py --env=square_mjx --generator=flow \
  --scales=${SCALES:-0,0.6,0.8,1.0,1.2} --json=$OUT/noise_sensitivity_square_mjx_flow.json \
  > $OUT/noise_sensitivity_square_mjx_flow.log 2>&1 &
wait
echo "== pretrain"; grep -v -i warp $OUT/pretrain_square_mjx_diffusion.log | grep -v "^ *$" | tail -12
echo "== noise"; grep -v -i warp $OUT/noise_sensitivity_square_mjx_flow.log | grep "s=" | tail -6
[ -d $OUT/pol ] && tar -C $OUT/pol -cf $OUT/policies.tar . && rm -rf $OUT/pol
ls -la $OUT
