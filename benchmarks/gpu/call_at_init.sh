# GPU call (one 10-minute command): the untrained actor's success on the cpu-scale fig4 runs' own
# reporting and selection episodes (benchmarks/agent_at_init.py, eval mode sample: the level an
# arm reaches with no update at all, docs/RESULTS.md), for the DSRL and DLSRL run folders of
# results/fig4-cpu_plain on Can and Lift, beside the Can base policy under the untrained actor's noise
# and the widest noise a bound allows (benchmarks/noise_sensitivity.py --noise). One process per
# folder, sharing the card; each writes its JSON when done (about 17 min per Can folder on the
# 2-core CPU). RUNS: space-separated run folders (default: all of them without agent_at_init.json).
# Returns at_init.tar: <run folder>/agent_at_init.json and .log, and noise_sensitivity_can_mjx_diffusion.json
# (through call_noise.sh; docs/data/actor_noise_can_mjx_diffusion.json once fetched).
source benchmarks/gpu/setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.1
T=${AT_INIT_TIMEOUT:-540}
DEFAULT=$(for d in results/fig4-cpu_plain/{can_mjx,lift_mjx}/{dsrl,dlsrl}/seeds=*; do
  [ -f $d/agent_at_init.json ] || echo $d; done)
for d in ${RUNS:-$DEFAULT}; do
  mkdir -p $OUT/$d
  timeout $T python3 benchmarks/agent_at_init.py $d --modes=sample --json=$OUT/$d/agent_at_init.json \
    > $OUT/$d/agent_at_init.log 2>&1 &
done
[ -n "${NO_NOISE:-}" ] || NOISE_TIMEOUT=$T POLICIES=can_mjx:diffusion SCALES=1 \
  NOISE=tanh:2.5,tanh:1,uniform:1,uniform:2.5 bash benchmarks/gpu/call_noise.sh > $OUT/call_noise.out 2>&1 &
wait
echo "done after $SECONDS s"
for f in $(find $OUT -name '*.log'); do echo "== $f"; grep -v -i warp $f | tail -6; done
(cd $OUT && tar -cf at_init.tar results noise_sensitivity_can_mjx_diffusion.* 2>/dev/null; rm -rf results)
ls -la $OUT
