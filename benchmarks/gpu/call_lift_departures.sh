# GPU call (one 10-minute command): issue 10 item 4 on the GPU's speed. Each departure of the cpu
# preset from the paper / DSRL reverted one at a time, 3 seeds each, beside the cpu preset itself
# (the main command `python train.py --env=lift_mjx`): 80k env steps, evaluations every 20k on
# the same 100 reporting + 50 selection episodes of eval seed 0 as docs/RESULTS.md's runs.
# A departure is justified when reverting it lowers the selection success (summary.json's
# selection_success_mean); the reporting episodes are the result, read after that.
# One process per arm, sharing the card; a process cut off by the time limit still returns the
# evaluations it made. Returns lift_departures.tar (metrics.jsonl, config.json, summary.json).
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.12
T=${TRAIN_TIMEOUT:-540}; STEPS=${STEPS:-80000}
# The study's preset is the cpu preset as it stood before its alpha_lr went back to DSRL's 3e-4
# (2026-12-18, decided by this study at cpu scale): every arm keeps alpha_lr 1e-2 but its own.
STUDY="--alpha-lr=1e-2"
declare -A ARMS=(
  [preset]=""
  [tau]="--tau=0.005"
  [critic_lr]="--critic-lr=3e-4"
  [alpha_lr]="--alpha-lr=3e-4"
  [entropy]="--latent-regulariser=entropy --target-entropy=0"
  [no_warmup]="--actor-delay-updates=0"
  [unbounded]="--mapper-bound=none"
)
for arm in ${ONLY:-${!ARMS[@]}}; do
  timeout $T python3 train.py --env=lift_mjx --preset=cpu $STUDY ${ARMS[$arm]} --seeds=3 --steps=$STEPS \
    --no-checkpoints --no-progress --out=$OUT/lift_$arm > $OUT/train_$arm.log 2>&1 &
done
wait
for f in $OUT/train_*.log; do echo "== $f"; grep -v -i warp $f | tail -4; done
python3 benchmarks/gpu/summarise_runs.py $OUT
tar -cf $OUT/lift_departures.tar -C $OUT $(cd $OUT && ls -d lift_*) && rm -rf $OUT/lift_*/
ls -la $OUT
