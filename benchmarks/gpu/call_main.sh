# One GPU call: Can/Square base policies (4 processes on the one GPU), the generator
# benchmark, then DLSRL and DSRL on can_mjx side by side until the time budget runs out.
# Everything that comes back is packed into $OUT/results.tar (+ short text files).
source benchmarks/gpu/setup.sh || exit 1
T0=$SECONDS; BUDGET=${BUDGET:-540}
left() { echo $(( BUDGET - (SECONDS - T0) )); }
mkdir -p /tmp/pol /tmp/runs /tmp/logs
for env in can_mjx square_mjx; do for gen in diffusion flow; do
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.12 timeout ${PRETRAIN_TIMEOUT:-330} python3 -m dlsrl_jax.pretrain --env=$env --generator=$gen \
     --out=/tmp/pol --data-dir=/tmp/data_$gen --no-progress > /tmp/logs/pretrain_${env}_$gen.log 2>&1 &
  [ $env$gen = can_mjxdiffusion ] && CAN_PID=$!
done; done
XLA_PYTHON_CLIENT_MEM_FRACTION=0.05 python3 benchmarks/generator_throughput.py --batch 256 --train-steps 50 > /tmp/logs/generator_throughput.txt 2>&1
# wait for the Can diffusion policy, then start the two learners
while kill -0 $CAN_PID 2>/dev/null && [ $(left) -gt 200 ]; do sleep 5; done
echo "can diffusion ready at $((SECONDS-T0)) s"
for algo in dlsrl dsrl; do
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.2 timeout $(( $(left) - 25 )) python3 train.py --env=can_mjx --algo=$algo --preset=gpu \
    --policy-path=/tmp/pol/can_mjx_diffusion --steps=2000000 --eval-every=100000 --eval-episodes=100 \
    --out=/tmp/runs/can_$algo --no-progress > /tmp/logs/train_can_$algo.log 2>&1 &
done
wait
echo "all done at $((SECONDS-T0)) s"
cat /tmp/logs/generator_throughput.txt | grep -v -i warp
for f in /tmp/logs/pretrain_*.log; do echo "== $f"; grep -v -i warp $f | tail -6; done
for a in dlsrl dsrl; do echo "== train $a"; grep -v -i warp /tmp/logs/train_can_$a.log | tail -8; cat /tmp/runs/can_$a/metrics.jsonl 2>/dev/null | cut -c1-300; done
tar -cf $OUT/results.tar -C /tmp pol logs $(cd /tmp && find runs -name metrics.jsonl -o -name config.json -o -name '*.png')
ls -la $OUT
