"""Instruction counts of GainSchedule: reset, the first update after it, moving ramp steps, a hold
that splits a group and the next held step (20 rounds); prints a hash of the final K, K' bits."""
import os, sys
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cgctl, json
import numpy as np
from umvic_ros.model import ArmModel
from umvic_ros.params import load_config
from umvic_ros.params.loader import load_params_file
from umvic_ros.paths import config_path
m = ArmModel()
cfg = load_config(load_params_file(config_path("umvic.yaml")), m)
S = cfg.gains.make_schedule(m.joint_names)
z = np.zeros(m.n); one = z + 1.0
te = z.copy(); te[3] = 0.1
cgctl.part("noop")
P = {k: cgctl.part(k) for k in ("reset", "first update (targets, compact, groups)", "ramp update (moving)", "hold split update", "next held update")}
def seq():
    P["reset"](S.reset, 0.0)
    P["first update (targets, compact, groups)"](S.update, 0.0005, z, one, z)
    for i in range(10):
        P["ramp update (moving)"](S.update, 0.001 + i * 5e-4, z, one, z)
    P["hold split update"](S.update, 0.0065, te, z, z)
    P["next held update"](S.update, 0.007, te, z, z)
    return S.gains.array.copy(), S.rates.array.copy()
seq()
cgctl.start()
for _ in range(20):
    seq()
cgctl.stop()
K, R = seq()
print("CGLABELS " + json.dumps({"labels": cgctl.labels(), "n": 20, "skip": 0}))
import hashlib; print("KR", hashlib.sha256(K.tobytes() + R.tobytes()).hexdigest())
