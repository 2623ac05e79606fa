# GPU call (one 10-minute command): the noise-sensitivity rows of shipped base policies
# (issue 9, item 7): success over 200 seeded episodes at z = s N(0, I) for s in 0, 0.6, 0.8,
# 1.0, 1.2, one process per policy sharing the card. Each process writes its JSON after every
# scale, so one cut off by the time limit still returns the scales it finished.
# POLICIES: space-separated env:generator pairs (default: the two Square policies, whose rows
# take hours on the 2-core CPU). NOISE: noise_sensitivity.py's --noise (default: its normal);
# the memory fraction can be set from outside (XLA_PYTHON_CLIENT_MEM_FRACTION).
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.3}
T=${NOISE_TIMEOUT:-560}
for pol in ${POLICIES:-square_mjx:diffusion square_mjx:flow}; do
  env=${pol%%:*}; gen=${pol##*:}
  timeout $T python3 benchmarks/noise_sensitivity.py --env=$env --generator=$gen \
    --scales=${SCALES:-0,0.6,0.8,1.0,1.2} ${NOISE:+--noise=$NOISE} --json=$OUT/noise_sensitivity_${env}_$gen.json \
    > $OUT/noise_sensitivity_${env}_$gen.log 2>&1 &
done
wait
for f in $OUT/noise_sensitivity_*.log; do echo "== $f"; grep -v -i warp $f | grep "s=" | tail -6; done
