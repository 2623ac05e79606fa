# GPU call: env throughput (per task, one process each) and generator throughput.
source benchmarks/gpu/setup.sh || exit 1
for env in lift_mjx can_mjx square_mjx; do
  timeout 75 python3 benchmarks/env_throughput.py --envs=$env --batch-sizes=1024,4096,16384 --steps=20 --repeats=2 \
    --classic-steps=100 --out=$OUT/env_throughput_$env.json 2>&1 | grep -v -i warp | tail -8
done
timeout 45 python3 benchmarks/generator_throughput.py --batch 256 --train-steps 20 2>&1 | grep -v -i warp | tee $OUT/generator_throughput.txt
