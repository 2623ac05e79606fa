# GPU call (one command of about 8 minutes): the two Square items of issue 9 side by side on the
# card: square_mjx_diffusion retrained towards its 10-35 % band (call_policies6.sh) and the
# noise-sensitivity row of the shipped square_mjx_flow (call_noise.sh; its JSON is written after
# every scale). Sized for a session with less than 10 minutes of device time left.
source benchmarks/gpu/setup.sh || exit 1
ENVS=square_mjx GENS=diffusion PRETRAIN_TIMEOUT=${PRETRAIN_TIMEOUT:-480} MAX_TRAIN=${MAX_TRAIN:-400} \
  bash benchmarks/gpu/call_policies6.sh > $OUT/call_policies6.out 2>&1 &
POLICIES=square_mjx:flow NOISE_TIMEOUT=${NOISE_TIMEOUT:-470} \
  bash benchmarks/gpu/call_noise.sh > $OUT/call_noise.out 2>&1 &
wait
cat $OUT/call_policies6.out $OUT/call_noise.out
