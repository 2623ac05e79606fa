# GPU call (one command of at most 10 minutes; repeat on the warm machine to continue): does the
# gpu-scale Can collapse of 2026-12-17 (DLSRL, 5 seeds, 0 % within 50k env steps of the first
# update; docs/RESULTS.md "Fig. 4 on Can, gpu scale") survive the entropy term in [-1, 1] units
# (agent.Latents.entropy_logp, since 2026-12-17), and does DSRL-NA's noise bound of 1 avoid it?
# DLSRL at the gpu preset on Can, 2 seeds x noise_magnitude 1.0 / 2.5 as one vmapped program,
# with a shorter random-noise warm-up (250 iterations = 50k env steps instead of 1501) so that the
# learning phase is reached in the first call: 200k env steps per agent, evaluated every 50k.
# Runs in gpu_runs/can_collapse (kept while the machine is warm; a later call resumes from its last
# checkpoint); returns metrics.tar (each agent's metrics.jsonl and config, no checkpoints).
source benchmarks/gpu/setup.sh || exit 1
T=${TRAIN_TIMEOUT:-540}
DIR=gpu_runs/can_collapse
mkdir -p gpu_runs
RESUME=(); [ -d $DIR/checkpoints/latest ] && RESUME=(--resume)
timeout $T python3 train.py --env=can_mjx --algo=dlsrl --preset=gpu --seeds=2 \
  --initial-random-iterations=250 --steps=${STEPS:-200000} --sweep noise_magnitude=1.0,2.5 \
  --out=$DIR --no-progress "${RESUME[@]}" > $OUT/train.log 2>&1
echo "train.py exit status $? after $SECONDS s (124: stopped by the ${T} s limit)"
grep -v -i warp $OUT/train.log | tail -n 15
tar -cf $OUT/metrics.tar --exclude=checkpoints -C gpu_runs can_collapse
ls -la $OUT
