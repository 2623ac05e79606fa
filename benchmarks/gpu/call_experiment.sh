# GPU call (one command of at most 10 minutes): one of the paper's experiments at its own budget
# (`--scale=gpu`), cut into calls. Each call runs
#   python -m dlsrl_jax.experiments $EXP --scale=gpu [--env ...] [--methods ...]
# for TRAIN_TIMEOUT seconds in gpu_runs/$EXP-gpu, an ignored folder of the device's checkout that
# stays there while the machine is warm, so the next call (the same command within the machine's
# idle time) resumes from the runs' last checkpoints (written at every evaluation, every 50k env
# steps per agent). A run cut off between two evaluations loses the work since the last one.
# Every call then redraws the experiment's tables and figure (`--report`) and returns them with
# each run's metrics.jsonl, config.json and summaries in experiment.tar (checkpoints stay behind:
# they hold the replay buffers). A fresh machine starts the experiment from the beginning.
#   EXP=fig4 ENVS=can_mjx METHODS=base,dlsrl,dsrl bash benchmarks/gpu/call_experiment.sh
#   EXP=fig6 | EXP=fig7 ENVS=can_mjx | EXP=table1 ENVS=can_mjx      (docs/gpu.md lists the owed ones)
# SCALE=cpu runs the cpu scale's experiment on the card instead (same runs, episodes and budget as
# the 2-core CPU's results/<EXP>-cpu, so their numbers compare; in gpu_runs/$EXP-cpu).
# AGENTS sets --agents-per-program (default 20, the gpu scale's, at either scale: the cpu scale's
# one seed per program suits the 2-core CPU, not the card; fewer agents reach their first
# checkpoint sooner, which matters when the machine may be taken back).
# PROFILE=<env> first profiles one gpu-preset training iteration on that task
# (benchmarks/profile_update.py: the parts' times, kernel counts and a jax.profiler trace), for at
# most PROFILE_TIMEOUT seconds (default 200); it returns profile.json and trace.tgz. EXP= alone
# (empty) runs only the profile.
source benchmarks/gpu/setup.sh || exit 1
if [ -n "${PROFILE:-}" ]; then
  timeout ${PROFILE_TIMEOUT:-200} python3 benchmarks/profile_update.py --preset=gpu --env=$PROFILE \
    --json=$OUT/profile.json --trace=/tmp/trace 2>&1 | grep -v -i warp | tail -n 5
  echo "profile exit status $? after $SECONDS s"
  [ -d /tmp/trace ] && tar -czf $OUT/trace.tgz -C /tmp trace
fi
[ -z "${EXP:-}" ] && exit 0
T=${TRAIN_TIMEOUT:-540}
SCALE=${SCALE:-gpu}
# DIR: the experiment folder; a tracked one (results/<EXP>-<SCALE>) travels with the tree, so a
# call on a fresh machine skips the runs an earlier call finished and brought back.
DIR=${DIR:-gpu_runs/$EXP-$SCALE}
ARGS=(--scale=$SCALE --out=$DIR --no-progress)
for env in ${ENVS//,/ }; do ARGS+=(--env=$env); done
[ -n "${METHODS:-}" ] && ARGS+=(--methods=$METHODS)
ARGS+=(--agents-per-program=${AGENTS:-20})
mkdir -p gpu_runs "$DIR"
python3 -m dlsrl_jax.experiments $EXP "${ARGS[@]}" --plan 2>&1 | grep -v -i warp
timeout $T python3 -m dlsrl_jax.experiments $EXP "${ARGS[@]}" > $OUT/experiment.log 2>&1
echo "experiment command exit status $? after $SECONDS s (124: stopped by the ${T} s limit)"
grep -v -i warp $OUT/experiment.log | tail -n 20
python3 -m dlsrl_jax.experiments $EXP "${ARGS[@]}" --report 2>&1 | grep -v -i warp | tail -n 30
tar -cf $OUT/experiment.tar --exclude=checkpoints -C "$(dirname "$DIR")" "$(basename "$DIR")"
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv,noheader
ls -la $OUT
