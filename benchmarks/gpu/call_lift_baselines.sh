# GPU call (one 10-minute command): issue 11 item 4 on the GPU's speed. JSRL and DPPO on Lift at
# the cpu preset (their ALGO_PRESETS rows), 3 seeds each, 80k env steps, evaluated every 20k on
# the same 100 reporting + 50 selection episodes of eval seed 0 as the DLSRL / DSRL runs of
# call_lift_lambda.sh (two processes sharing the card). Returns lift_baselines.tar.
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.4
T=${TRAIN_TIMEOUT:-540}; STEPS=${STEPS:-80000}
for algo in jsrl dppo; do
  timeout $T python3 train.py --env=lift_mjx --preset=cpu --algo=$algo --seeds=3 --steps=$STEPS \
    --no-checkpoints --no-progress --out=$OUT/lift_$algo > $OUT/train_$algo.log 2>&1 &
done
wait
for f in $OUT/train_*.log; do echo "== $f"; grep -v -i warp $f | tail -8; done
python3 benchmarks/gpu/summarise_runs.py $OUT
tar -cf $OUT/lift_baselines.tar -C $OUT lift_jsrl lift_dppo && rm -rf $OUT/lift_jsrl $OUT/lift_dppo
ls -la $OUT
