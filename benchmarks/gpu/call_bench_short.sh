# GPU call (short lease): Lift env throughput and generator throughput.
source benchmarks/gpu/setup.sh || exit 1
timeout 80 python3 benchmarks/env_throughput.py --envs=lift_mjx --batch-sizes=1024,4096,16384 --steps=20 --repeats=2 \
    --classic-steps=100 --out=$OUT/env_throughput_lift_mjx.json 2>&1 | grep -v -i warp | tail -8
timeout 45 python3 benchmarks/generator_throughput.py --batch 256 --train-steps 20 2>&1 | grep -v -i warp | tee $OUT/generator_throughput.txt
