# GPU call (one 10-minute command): the fused training loop at the GPU preset on Can with 1 and
# 8 agents (env steps/s, updates/s; issue 12's "8-agent sweep within 3x one agent's time"), then
# where one update's time goes (decodes, critic MLPs, actor).
source benchmarks/gpu/setup.sh || exit 1
T0=$SECONDS
say() { echo "== $* ($((SECONDS - T0)) s)"; }
say train throughput
timeout ${TRAIN_TIMEOUT:-420} python3 benchmarks/train_throughput.py --env=can_mjx --preset=gpu --agents=1,8 \
  --eval-every=8000 --intervals=2 --eval-episodes=50 --json=$OUT/train_throughput_can.json 2>&1 \
  | grep -v -i warp | tail -8
say update breakdown
timeout ${BREAKDOWN_TIMEOUT:-150} python3 benchmarks/update_breakdown.py --preset=gpu --env=can_mjx \
  --json=$OUT/update_breakdown_can.json 2>&1 | grep -v -i warp | tail -12
say done
ls -la $OUT
