# The one GPU call: one command of at most 10 minutes on the device tool (carry [".whl"]; see
# docs/gpu.md). It sources benchmarks/gpu/setup.sh, runs one MODE, stops every process it started
# by the mode's time limit (the defaults leave room for the install and the packing inside the
# 600 s) and writes what it measured under $OUT. Numbers measured this way are in
# docs/performance.md, docs/generator.md and docs/RESULTS.md.
#
#   MODE=experiment   (default) one of the paper's experiments, resumable across calls
#   MODE=profile      one gpu-preset training iteration profiled (also: PROFILE=<env> EXP=)
#   MODE=xla-flags    that profile once per set of XLA flags (default: with and without CUDA graphs)
#   MODE=bench        env control steps/s of each task, and generator chunks/s
#   MODE=train-bench  the fused training loop with 1 and N agents, and one update's parts
#   MODE=bf16         bf16 block matmuls against fp32: generator, action deviation, loop
#   MODE=pretrain     base policies (task x generator), one process per policy
#   MODE=noise        noise-sensitivity rows of shipped base policies
#   MODE=at-init      untrained actors' success on a run folder's own episodes
#   MODE=train        one train.py run, resumed across calls while the machine is warm
#
# MODE=experiment: python -m dlsrl_jax.experiments $EXP --scale=$SCALE [--env ...] [--methods ...]
#   for TRAIN_TIMEOUT seconds (default 540) in DIR (default /tmp/gpu_runs/$EXP-$SCALE: outside the
#   carried tree, so it stays while the machine is warm and the same command within the machine's
#   30 s idle window resumes from the runs' last checkpoints, written at every evaluation; XLA's
#   compile cache, ~/.cache/dlsrl_jax/xla, stays likewise). A fresh machine first copies the
#   committed results/<EXP>-<SCALE> into DIR, so a later session's first call skips the runs that
#   earlier sessions finished and committed and runs the next unfinished seed group; untar each
#   call's experiment.tar into results/ and commit it. Then --report redraws the tables and figure; returns
#   experiment_<i>.log, experiment.tar (metrics.jsonl, timings.jsonl, config.json, summaries,
#   tables, figure; no checkpoints: they hold the replay buffers, about 146 MB per gpu-scale Can
#   agent, over the 64 MiB a call carries, so on a fresh machine an unfinished run restarts from
#   step 0), throughput.json (this call's intervals per run: env steps/s per agent with and
#   without the evaluations, seconds per evaluation, the card; benchmarks/gpu/throughput.py) and
#   gpu_util.csv.
#     EXP     fig4 | fig6 | fig7 | table1 | departures ... (empty with PROFILE set: profile only)
#     ENVS    comma list of tasks (--env each);  METHODS  comma list (--methods)
#     SCALE   gpu (default) or cpu: the cpu scale's runs, episodes and budget on the card, so the
#             numbers compare with the 2-core CPU's results/<EXP>-cpu
#     AGENTS  --agents-per-program (default: the scale's, 4 at gpu scale, 1 at cpu scale)
#     PROFILE=<env>  first run MODE=profile on that task (PROFILE_TIMEOUT, default 200 s)
#     DAEMON=1  run the experiment in its own process session, which outlives the call: the same
#             command on the warm machine waits on it instead of restarting it (no restore, no cut
#             interval per call); repeat it until it says the process has ended. DAEMON_RESERVE
#             (default 35) is the seconds a call keeps for packing; --time-limit is not used.
#     PARALLEL=N  N experiment commands side by side on the card (default 1), each with 0.9 / N of
#             its memory: the per-run locks give each command the next unfinished run, so
#             several small programs (cpu scale: latency-bound) share the card; logs experiment_<i>.log
#   EXP=fig4 ENVS=can_mjx METHODS=base,dlsrl,dsrl AGENTS=5 DIR=results/fig4-gpu bash benchmarks/gpu/call_experiment.sh
# MODE=profile: benchmarks/profile_update.py --preset=gpu on PROFILE (default can_mjx): the parts'
#   times, kernel counts and a jax.profiler trace; returns profile.json and trace.tgz.
#     PROFILE_TIMEOUT (default 200), PROFILE_DTYPE (float32 | bfloat16; the preset's by default)
# MODE=xla-flags: benchmarks/profile_update.py --preset=$PRESET (default cpu) on PROFILE (default
#   lift_mjx) once per XLA_VARIANTS entry, "name=flags" separated by spaces (default: default= and
#   graphs=, the latter adding while loops and conditionals to XLA's command buffers, so that a loop
#   runs on the card without a host round trip per iteration); PROFILE_TIMEOUT each (default 200).
#   Returns profile_<env>_<preset>_<name>.json. XLA_BENCH=env: benchmarks/env_throughput.py at
#   BATCHES (default 12,50) per variant instead (env_throughput_<env>_<name>.json).
# MODE=bench: benchmarks/generator_throughput.py (batch GEN_BATCH, default 256; GEN=0 skips it),
#   alone on the card, then benchmarks/env_throughput.py for each of ENVS (default all three) at
#   BATCHES (default 1024,4096,16384) beside raw mjx.step, one process per task sharing the card
#   (compilation, CPU-bound, dominates). Each env process writes its JSON after every batch size,
#   so one cut off by BENCH_TIMEOUT (default 450) still returns what it finished.
#   Returns generator_throughput.txt, env_throughput_<task>.json and .log.
# MODE=train-bench: benchmarks/train_throughput.py, the fused loop at the gpu preset on TASK
#   (default can_mjx) with AGENT_COUNTS agents (default 1,8; env steps/s, updates/s), for at most
#   TRAIN_TIMEOUT (default 400), then benchmarks/update_breakdown.py (decodes, critic MLPs, actor)
#   for at most BREAKDOWN_TIMEOUT (default 140). Returns train_throughput_<task>.json and
#   update_breakdown_<task>.json.
# MODE=bf16: fp32 against bf16 block matmuls in one call on one card: generator chunks/s at batch
#   256 and 4,096, benchmarks/matmul_precision.py's action deviations of the shipped policies, and
#   the fused loop on TASK (default can_mjx, 1 agent, TRAIN_TIMEOUT default 300). Returns
#   generator_precision_<batch>.txt, matmul_precision_gpu.json, train_precision_<task>.json.
# MODE=pretrain: python -m dlsrl_jax.pretrain for each of ENVS (default all three) x GENS (default
#   diffusion flow), one process per policy sharing the card: each collects its MH demos, trains
#   with probes and stops at the first probe in its band or after MAX_TRAIN seconds of training
#   (default 300; keeping the probed policy nearest the band), then evaluates on 200 seeded
#   episodes; killed after PRETRAIN_TIMEOUT (default 540). Returns policies.tar (checkpoints with
#   their metadata) and pretrain_<task>_<gen>.log.
#     PRETRAIN_ARGS  more pretrain flags for every process, e.g. Can's GPU recipe of
#                    configs/tasks.py: "--batch-size=256 --steps=20000 --warmup-steps=500
#                    --probe-first=250 --probe-every=2000 --eval-episodes=200"
#     EXTRA_diffusion / EXTRA_flow  more flags for that generator's processes, e.g.
#                    EXTRA_flow="--probe-every=800 --probe-first=0 --steps-per-call=50"
#     RESUME=1       continue each run from the complete state it saves every 2,000 steps (kept
#                    on the device while the machine is warm; MAX_TRAIN counts the earlier calls'
#                    training time), e.g. RESUME=1 MAX_TRAIN=1000 ENVS=square_mjx GENS=diffusion
#     MEM_FRACTION   each process's XLA_PYTHON_CLIENT_MEM_FRACTION (default 0.14)
# MODE=noise: benchmarks/analyses/noise_sensitivity.py for each of POLICIES (space-separated
#   task:generator pairs, default "square_mjx:diffusion square_mjx:flow"): success over 200 seeded
#   episodes at z = s N(0, I) for s in SCALES (default 0,0.6,0.8,1.0,1.2); NOISE is its --noise
#   (default normal; e.g. tanh:2.5,uniform:1). One process per policy sharing the card, each
#   writing its JSON after every scale; killed after NOISE_TIMEOUT (default 540). Returns
#   noise_sensitivity_<task>_<gen>.json and .log.
# MODE=at-init: benchmarks/analyses/agent_at_init.py (eval mode sample) for each run folder of RUNS
#   (default: the DSRL and DLSRL folders of results/fig4-cpu_plain on Can and Lift that have no
#   agent_at_init.json yet), one process per folder sharing the card, beside (unless NO_NOISE=1)
#   the Can diffusion base policy under the untrained actor's noise and the widest noise a bound
#   allows (MODE=noise with tanh:2.5,tanh:1,uniform:1,uniform:2.5 at scale 1). Killed after
#   AT_INIT_TIMEOUT (default 540). Returns at_init.tar (<run folder>/agent_at_init.json and .log,
#   noise_sensitivity_can_mjx_diffusion.json: docs/data/actor_noise_can_mjx_diffusion.json).
# MODE=train: python train.py $TRAIN_ARGS --out=gpu_runs/$NAME (NAME default "train"), resumed
#   with --resume when the folder holds a checkpoint (a warm machine), for TRAIN_TIMEOUT (default
#   540). Returns train.log and metrics.tar (each agent's metrics.jsonl and config; no
#   checkpoints). E.g. NAME=can_collapse TRAIN_ARGS="--env=can_mjx --algo=dlsrl --preset=gpu
#   --seeds=2 --initial-rollout-iterations=250 --steps=200000 --sweep noise_magnitude=1.0,2.5"
source benchmarks/gpu/setup.sh || exit 1
MODE=${MODE:-experiment}
T0=$SECONDS
CALL_START=$(date +%s)
say() { echo "== $* ($((SECONDS - T0)) s)"; }
quiet() { grep -v -i warp; }
# The tool kills the command at 600 s, and what is not yet in $OUT is lost: each mode's processes stop
# by CALL_LIMIT (default 585 s after the call began) less what packing their results needs.
CALL_LIMIT=${CALL_LIMIT:-585}
left() { echo $((CALL_LIMIT - SECONDS - $1)); }  # seconds left, keeping $1 in reserve
cap() { local t=$1 l=$(left $2); echo $((t < l ? t : l)); }  # min(limit $1, seconds left less $2)
# The card's utilisation every 5 s, so each call says whether the card or the launches bound it.
# Started from a subshell, so that no mode's `wait` waits for it.
( nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv,noheader -l 5 \
  > $OUT/gpu_util.csv 2>&1 & echo $! > /tmp/gpu_util.pid )

run_profile() {
  local env=${PROFILE:-can_mjx}
  say profile $env
  timeout $(cap ${PROFILE_TIMEOUT:-200} 10) python3 benchmarks/profile_update.py --preset=gpu --env=$env \
    ${PROFILE_DTYPE:+--matmul-dtype=$PROFILE_DTYPE} --json=$OUT/profile.json --trace=/tmp/trace 2>&1 \
    | quiet | tail -n 5
  echo "profile exit status $? after $SECONDS s"
  [ -d /tmp/trace ] && tar -czf $OUT/trace.tgz -C /tmp trace
}

run_xla_flags() {
  # The same profile once per XLA_VARIANTS entry (name=flags, space-separated): what XLA's command
  # buffers (CUDA graphs) for while loops and conditionals do to the MJX substeps' launch latency.
  local env=${PROFILE:-lift_mjx} preset=${PRESET:-cpu} v
  local graphs=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL
  for v in ${XLA_VARIANTS:-default= graphs=$graphs}; do
    if [ "${XLA_BENCH:-profile}" = env ]; then  # the env layer alone: control steps/s at BATCHES
      say env throughput $env batches ${BATCHES:-12,50} variant ${v%%=*}
      XLA_FLAGS="$XLA_FLAGS ${v#*=}" timeout $(cap ${PROFILE_TIMEOUT:-200} 5) python3 benchmarks/env_throughput.py \
        --envs=$env --batch-sizes=${BATCHES:-12,50} --steps=20 --repeats=2 --classic-steps=0 \
        --out=$OUT/env_throughput_${env}_${v%%=*}.json 2>&1 | quiet | tail -n 6
      continue
    fi
    say profile $env preset $preset variant ${v%%=*}
    XLA_FLAGS="$XLA_FLAGS ${v#*=}" timeout $(cap ${PROFILE_TIMEOUT:-200} 10) python3 benchmarks/profile_update.py \
      --preset=$preset --env=$env --json=$OUT/profile_${env}_${preset}_${v%%=*}.json 2>&1 | quiet | tail -n 12
  done
}

experiment_setup() {
  # sets DIR and ARGS (the experiments CLI's flags) for $EXP at $SCALE
  SCALE=${SCALE:-gpu}
  # outside the carried tree: the tree the next call sends replaces the device's checkout, /tmp stays
  DIR=${DIR:-/tmp/gpu_runs/$EXP-$SCALE}
  ARGS=(--scale=$SCALE --out=$DIR --no-progress)
  for env in ${ENVS//,/ }; do ARGS+=(--env=$env); done
  [ -n "${METHODS:-}" ] && ARGS+=(--methods=$METHODS)
  [ -n "${AGENTS:-}" ] && ARGS+=(--agents-per-program=$AGENTS)
  # A fresh machine starts DIR from the committed results/<EXP>-<SCALE>, so the runs an earlier
  # session finished and committed are skipped and the next unfinished one (the next seed group) runs.
  if [ ! -d "$DIR" ] && [ -d "results/$EXP-$SCALE" ] && [ "$DIR" != "results/$EXP-$SCALE" ]; then
    mkdir -p "$(dirname "$DIR")" && cp -r "results/$EXP-$SCALE" "$DIR" && echo "started $DIR from results/$EXP-$SCALE"
  fi
  mkdir -p "$DIR"
}

run_experiment() {
  [ -n "${PROFILE:-}" ] && run_profile
  [ -z "${EXP:-}" ] && return 0
  experiment_setup
  [ -n "${DAEMON:-}" ] && { run_experiment_daemon; return; }
  # the training stops by TRAIN_TIMEOUT or 45 s before CALL_LIMIT (the report and the packing)
  local T=$(cap ${TRAIN_TIMEOUT:-540} 45) n=${PARALLEL:-1} i pids=()
  # the runs stop at the last evaluation that ends in time (--time-limit, counted once python has
  # started: 15 s of slack for its imports); the timeout only backs it up
  ARGS+=(--time-limit=$((T - 15)))
  for i in $(seq 1 $n); do
    [ $i -gt 1 ] && sleep 2  # the first takes the first run's lock; each next one takes the next run
    XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM_FRACTION:-$(python3 -c "print(min(0.75, 0.9 / $n))")} \
      timeout $((T - 2 * (i - 1))) python3 -m dlsrl_jax.experiments $EXP "${ARGS[@]}" > $OUT/experiment_$i.log 2>&1 &
    pids+=($!)
  done
  wait "${pids[@]}"
  echo "experiment commands ($n side by side) done after $SECONDS s (each stopped by the ${T} s limit at the latest)"
  for i in $(seq 1 $n); do echo "-- experiment_$i.log"; quiet < $OUT/experiment_$i.log | tail -n $((30 / n + 4)); done
  pack_experiment "$DIR"  # the metrics first, should the report not finish
  throughput_row "$DIR"
  timeout $(left 8) python3 -m dlsrl_jax.experiments $EXP "${ARGS[@]}" --report 2>&1 | quiet | tail -n 30
  pack_experiment "$DIR"
}

run_experiment_daemon() {
  # DAEMON=1: the experiment runs in its own process session (setsid), which the device tool leaves
  # running when a call returns, so one process trains through every call of a warm machine: no
  # restart, checkpoint restore or cut interval per call. Each call starts it if it is not running,
  # waits while it runs until CALL_LIMIT less the packing's reserve, and returns what it has written.
  local pidfile=$DIR.pid log=$DIR.log
  if [ -f "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null; then
    echo "the experiment an earlier call started is running (pid $(cat "$pidfile"))"
  else
    XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM_FRACTION:-0.75} setsid bash -c \
      'echo $$ > "$0"; exec python3 -m dlsrl_jax.experiments "$@"' "$pidfile" $EXP "${ARGS[@]}" \
      > "$log" 2>&1 < /dev/null &
    sleep 5
    kill -0 "$(cat "$pidfile")" 2>/dev/null && echo "started the experiment (pid $(cat "$pidfile"))" \
      || echo "the experiment did not start or ended at once: see experiment_1.log"
  fi
  local until=$((CALL_LIMIT - ${DAEMON_RESERVE:-35}))
  while kill -0 "$(cat "$pidfile")" 2>/dev/null && [ $SECONDS -lt $until ]; do sleep 5; done
  kill -0 "$(cat "$pidfile")" 2>/dev/null && echo "still running after $SECONDS s; the next call on this machine waits on it" \
    || echo "the experiment process has ended (after $SECONDS s of this call)"
  cp "$log" $OUT/experiment_1.log
  quiet < "$log" | tail -n 30
  pack_experiment "$DIR"
  JAX_PLATFORMS=cpu throughput_row "$DIR"
}

throughput_row() {
  # this call's intervals in every run folder under $1: env steps/s per agent, seconds per evaluation, card
  timeout 20 python3 benchmarks/gpu/throughput.py "$1" --since=$CALL_START \
    --card="$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1)" --json=$OUT/throughput.json 2>&1 | quiet
}

pack_experiment() {
  # --warning=no-file-changed: a running experiment may append to a file while it is read
  tar -cf $OUT/experiment.tar --warning=no-file-changed --exclude=checkpoints --exclude='*.lock' \
    -C "$(dirname "$1")" "$(basename "$1")" || true
}

run_bench() {
  if [ "${GEN:-1}" != 0 ]; then
    say generator throughput
    timeout 60 python3 benchmarks/generator_throughput.py --batch ${GEN_BATCH:-256} --train-steps 20 2>&1 \
      | quiet | tee $OUT/generator_throughput.txt
  fi
  say env throughput
  local envs=${ENVS:-lift_mjx,can_mjx,square_mjx}
  for env in ${envs//,/ }; do
    XLA_PYTHON_CLIENT_MEM_FRACTION=0.3 timeout $(cap ${BENCH_TIMEOUT:-450} 10) python3 benchmarks/env_throughput.py \
      --envs=$env --batch-sizes=${BATCHES:-1024,4096,16384} --steps=20 --repeats=2 --classic-steps=50 \
      --out=$OUT/env_throughput_$env.json > $OUT/env_throughput_$env.log 2>&1 &
  done
  wait
  for f in $OUT/env_throughput_*.log; do echo "-- $f"; quiet < $f | tail -6; done
}

run_train_bench() {
  local env=${TASK:-can_mjx}
  say train throughput $env agents ${AGENT_COUNTS:-1,8}
  timeout $(cap ${TRAIN_TIMEOUT:-400} 20) python3 benchmarks/train_throughput.py --env=$env --preset=gpu \
    --agents=${AGENT_COUNTS:-1,8} --eval-every=8000 --intervals=2 --eval-episodes=50 \
    --json=$OUT/train_throughput_$env.json 2>&1 | quiet | tail -8
  say update breakdown
  timeout $(cap ${BREAKDOWN_TIMEOUT:-140} 5) python3 benchmarks/update_breakdown.py --preset=gpu --env=$env \
    --json=$OUT/update_breakdown_$env.json 2>&1 | quiet | tail -12
}

run_bf16() {
  local env=${TASK:-can_mjx}
  say generator fp32 / bf16
  for b in 256 4096; do
    timeout 60 python3 benchmarks/generator_throughput.py --batch $b --repeats 20 \
      --matmul-dtype=float32,bfloat16 2>&1 | quiet | tee $OUT/generator_precision_$b.txt | tail -8
  done
  say matmul precision
  timeout 80 python3 benchmarks/matmul_precision.py --json=$OUT/matmul_precision_gpu.json 2>&1 | quiet | tail -12
  say train throughput fp32 / bf16
  timeout $(cap ${TRAIN_TIMEOUT:-300} 10) python3 benchmarks/train_throughput.py --env=$env --preset=gpu --agents=1 \
    --matmul-dtype=float32,bfloat16 --eval-every=8000 --intervals=2 --eval-episodes=50 \
    --json=$OUT/train_precision_$env.json 2>&1 | quiet | tail -8
}

run_pretrain() {
  local envs=${ENVS:-lift_mjx,can_mjx,square_mjx} gens=${GENS:-diffusion,flow}
  for env in ${envs//,/ }; do for gen in ${gens//,/ }; do
    local extra=EXTRA_$gen
    XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM_FRACTION:-0.14} timeout $(cap ${PRETRAIN_TIMEOUT:-540} 20) \
      python3 -m dlsrl_jax.pretrain --env=$env --generator=$gen --out=$OUT/pol \
      --data-dir=/tmp/data_${env}_$gen --save-every=2000 --max-train-seconds=${MAX_TRAIN:-300} \
      --no-progress ${RESUME:+--resume} ${PRETRAIN_ARGS:-} ${!extra:-} > $OUT/pretrain_${env}_$gen.log 2>&1 &
  done; done
  wait
  for f in $OUT/pretrain_*.log; do echo "-- $f"; quiet < $f | grep -v "^ *$" | tail -12; done
  [ -d $OUT/pol ] && tar -C $OUT/pol -cf $OUT/policies.tar . && rm -rf $OUT/pol
}

run_noise() {
  local mem=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.3}
  for pol in ${POLICIES:-square_mjx:diffusion square_mjx:flow}; do
    local env=${pol%%:*} gen=${pol##*:}
    XLA_PYTHON_CLIENT_MEM_FRACTION=$mem timeout $(cap ${NOISE_TIMEOUT:-540} 10) python3 benchmarks/analyses/noise_sensitivity.py \
      --env=$env --generator=$gen --scales=${SCALES:-0,0.6,0.8,1.0,1.2} ${NOISE:+--noise=$NOISE} \
      --json=$OUT/noise_sensitivity_${env}_$gen.json > $OUT/noise_sensitivity_${env}_$gen.log 2>&1 &
  done
  wait
  for f in $OUT/noise_sensitivity_*.log; do echo "-- $f"; quiet < $f | grep "s=" | tail -6; done
}

run_at_init() {
  local T=$(cap ${AT_INIT_TIMEOUT:-540} 20)
  local default=$(for d in results/fig4-cpu_plain/{can_mjx,lift_mjx}/{dsrl,dlsrl}/seeds=*; do
    [ -f $d/agent_at_init.json ] || echo $d; done)
  for d in ${RUNS:-$default}; do
    mkdir -p $OUT/$d
    XLA_PYTHON_CLIENT_MEM_FRACTION=0.1 timeout $T python3 benchmarks/analyses/agent_at_init.py $d --modes=sample \
      --json=$OUT/$d/agent_at_init.json > $OUT/$d/agent_at_init.log 2>&1 &
  done
  [ -n "${NO_NOISE:-}" ] || XLA_PYTHON_CLIENT_MEM_FRACTION=0.1 NOISE_TIMEOUT=$T POLICIES=can_mjx:diffusion SCALES=1 \
    NOISE=tanh:2.5,tanh:1,uniform:1,uniform:2.5 run_noise > $OUT/noise.out 2>&1 &
  wait
  for f in $(find $OUT -name '*.log'); do echo "-- $f"; quiet < $f | tail -6; done
  (cd $OUT && tar -cf at_init.tar results noise_sensitivity_can_mjx_diffusion.* 2>/dev/null; rm -rf results)
}

run_train() {
  [ -n "${TRAIN_ARGS:-}" ] || { echo "MODE=train needs TRAIN_ARGS (train.py flags)"; return 2; }
  local T=$(cap ${TRAIN_TIMEOUT:-540} 20) DIR=gpu_runs/${NAME:-train}
  mkdir -p gpu_runs
  local RESUME_FLAG=(); [ -d $DIR/checkpoints/latest ] && RESUME_FLAG=(--resume)
  timeout $T python3 train.py $TRAIN_ARGS --out=$DIR --no-progress "${RESUME_FLAG[@]}" > $OUT/train.log 2>&1
  echo "train.py exit status $? after $SECONDS s (124: stopped by the ${T} s limit)"
  quiet < $OUT/train.log | tail -n 15
  tar -cf $OUT/metrics.tar --exclude=checkpoints -C gpu_runs "$(basename $DIR)"
}

case $MODE in
  experiment) run_experiment ;;
  profile) run_profile ;;
  xla-flags) run_xla_flags ;;
  bench) run_bench ;;
  train-bench) run_train_bench ;;
  bf16) run_bf16 ;;
  pretrain) run_pretrain ;;
  noise) run_noise ;;
  at-init) run_at_init ;;
  train) run_train ;;
  *) echo "unknown MODE=$MODE (experiment profile xla-flags bench train-bench bf16 pretrain noise at-init train)"; exit 2 ;;
esac
STATUS=$?
kill $(cat /tmp/gpu_util.pid) 2>/dev/null
say done MODE=$MODE
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv,noheader
ls -la $OUT
exit $STATUS
