# GPU call (one 10-minute command): all six base policies (3 tasks x diffusion/flow) on the
# rebuilt envs, one process per policy sharing the card. Each process collects its MH demos,
# trains with probes and stops at the first probe in the band or after MAX_TRAIN seconds
# (keeping the probed policy nearest the band), then evaluates it on 200 seeded episodes.
# Returns policies.tar (the six checkpoints with their metadata) and the logs.
# EXTRA_diffusion / EXTRA_flow: more pretrain flags for that generator's processes, e.g.
# EXTRA_flow="--probe-every=800 --probe-first=0 --steps-per-call=50".
# RESUME=1: continue each run from the complete state it saved every 2,000 steps
# (runs/pretrain_resume/, kept on the device while the machine is warm; the data in /tmp too),
# e.g. a second call `RESUME=1 MAX_TRAIN=1000 ENVS=square_mjx GENS=diffusion` on a warm
# machine trains on to 1,000 s in all (MAX_TRAIN counts the earlier calls' training time).
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.14
T=${PRETRAIN_TIMEOUT:-560}; MAX_TRAIN=${MAX_TRAIN:-300}
for env in ${ENVS:-lift_mjx can_mjx square_mjx}; do for gen in ${GENS:-diffusion flow}; do
  extra=EXTRA_$gen
  timeout $T python3 -m dlsrl_jax.pretrain --env=$env --generator=$gen --out=$OUT/pol \
     --data-dir=/tmp/data_${env}_$gen --save-every=2000 --max-train-seconds=$MAX_TRAIN \
     --no-progress ${RESUME:+--resume} ${!extra} > $OUT/pretrain_${env}_$gen.log 2>&1 &
done; done
wait
for f in $OUT/pretrain_*.log; do echo "== $f"; grep -v -i warp $f | grep -v "^ *$" | tail -12; done
tar -C $OUT/pol -cf $OUT/policies.tar . && rm -rf $OUT/pol
ls -la $OUT
