# GPU call for a short lease (< 5 min): generator throughput, then env throughput of each task.
source benchmarks/gpu/setup.sh || exit 1
timeout 50 python3 benchmarks/generator_throughput.py --batch 256 --train-steps 20 2>&1 | grep -v -i warp | tee $OUT/generator_throughput.txt
for env in lift_mjx can_mjx square_mjx; do
  timeout 60 python3 benchmarks/env_throughput.py --envs=$env --batch-sizes=1024,4096 --steps=20 --repeats=2 \
    --classic-steps=50 --out=$OUT/env_throughput_$env.json 2>&1 | grep -v -i warp | tail -6
done
