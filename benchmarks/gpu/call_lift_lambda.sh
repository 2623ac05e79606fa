# GPU call (one 10-minute command): issue 9 item 8 on the GPU's speed. The main command's own
# configuration (`python train.py --env=lift_mjx`, the cpu preset: 4 envs, batch 32, 80k env
# steps, evaluations every 20k on 100 reporting + 50 selection episodes of eval seed 0) as one
# program of a lambda_inj grid x 3 seeds, beside DSRL at the same preset x 3 seeds and the
# preset's lambda_inj reached by a linear ramp over RAMP updates x 3 seeds (processes sharing the
# card). The choice of lambda_inj reads the selection episodes only (summary.json's
# selection_success_mean); the reporting episodes are the result.
# Returns lift_lambda.tar (per-agent metrics.jsonl, config.json, summary.json, plots).
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
T=${TRAIN_TIMEOUT:-540}; STEPS=${STEPS:-80000}
timeout $T python3 train.py --env=lift_mjx --preset=cpu --sweep lambda_inj=${LAMBDAS:-0,0.005,0.01,0.03} \
  --seeds=3 --steps=$STEPS --no-checkpoints --no-progress --out=$OUT/lift_dlsrl > $OUT/train_dlsrl.log 2>&1 &
timeout $T python3 train.py --env=lift_mjx --preset=cpu --algo=dsrl --seeds=3 --steps=$STEPS \
  --no-checkpoints --no-progress --out=$OUT/lift_dsrl > $OUT/train_dsrl.log 2>&1 &
timeout $T python3 train.py --env=lift_mjx --preset=cpu --inj-ramp-updates=${RAMP:-4000} --seeds=3 --steps=$STEPS \
  --no-checkpoints --no-progress --out=$OUT/lift_ramp > $OUT/train_ramp.log 2>&1 &
wait
for f in $OUT/train_*.log; do echo "== $f"; grep -v -i warp $f | tail -8; done
python3 benchmarks/gpu/summarise_runs.py $OUT
tar -cf $OUT/lift_lambda.tar -C $OUT lift_dlsrl lift_dsrl lift_ramp && rm -rf $OUT/lift_dlsrl $OUT/lift_dsrl $OUT/lift_ramp
ls -la $OUT
