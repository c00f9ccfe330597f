#!/bin/bash
# bench_sitting.sh BEFORE HEAD OUT: one sitting of the per-step benchmarks, BEFORE and HEAD (two
# checkouts of the package, run with this repo's .venv) interleaved over two passes (step, loop,
# lockstep on one CPU), then HEAD with joint_states alone and lockstep unpinned, two passes each.
# Writes OUT/NAME.json, OUT/NAME.out and OUT/log.txt (times, load, the CPU's steal jiffies).
set -u
before=$(cd "$1" && pwd); head=$(cd "$2" && pwd); out=$3
mkdir -p "$out"; log=$out/log.txt
py=${PY:-$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/python}
stamp() { echo "$(date +%T) load $(cut -d' ' -f1-3 /proc/loadavg) steal $(awk '/^cpu /{print $9}' /proc/stat) :: $*" >> "$log"; }
run() {
  local name=$1 co=$2; shift 2
  stamp "start $name"
  (cd /tmp && PYTHONPATH=$co "$py" -m umvic_ros.bench.cli "$@" --json "$out/$name.json" > "$out/$name.out" 2>&1)
  stamp "end $name rc=$?"
  pkill -f umvic_ros.nodes; sleep 2
}
grep -m1 "model name" /proc/cpuinfo >> "$log"
for pass in 1 2; do
  for side in before head; do
    co=$before; [ $side = head ] && co=$head
    run step_${side}_$pass "$co" step --controllers umvic
    run loop_${side}_$pass "$co" loop --duration 10
    run lockcpu1_${side}_$pass "$co" lockstep --duration 2 --lean --cpu 1
  done
done
for pass in 1 2; do
  run loopjs_head_$pass "$head" loop --duration 10 --inputs spring_torque --sync latest \
      --controller-param loop.require_wrench=false
  run lockjs_head_$pass "$head" lockstep --duration 2 --lean --inputs spring_torque
  run lock_head_$pass "$head" lockstep --duration 2 --lean
  run lockjscpu1_head_$pass "$head" lockstep --duration 2 --lean --cpu 1 --inputs spring_torque
done
stamp done
