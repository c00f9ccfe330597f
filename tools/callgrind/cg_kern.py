"""Instruction counts of the runtime glue (guards, limiter) as numpy, Python floats and numba
(kernels.py; needs a python with numba: PY=... ./run.sh kern CHECKOUT cg_kern.py), and of np.sum
against ndarray.sum / np.add.reduce."""
import os, sys, json
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cgctl
import numpy as np
import builtins
src = open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "kernels.py")).read().split("g_nb(); l_nb()")[0].replace("cache=True", "cache=False")
exec(src)
g_nb(); l_nb()
x8 = np.random.rand(8)
fns = {"guards numpy (runtime now)": g_numpy, "guards python floats": g_py, "guards numba": g_nb,
       "limit numpy (runtime now)": l_numpy, "limit python floats": l_py, "limit numba": l_nb,
       "np.sum(x8)": lambda: np.sum(x8), "x8.sum()": lambda: x8.sum(), "np.add.reduce(x8)": lambda: np.add.reduce(x8)}
cgctl.part("noop")
parts = [(cgctl.part(k), f) for k, f in fns.items()]
cgctl.start()
for _ in range(200):
    for run, f in parts: run(f)
cgctl.stop()
print("CGLABELS " + json.dumps({"labels": cgctl.labels(), "n": 200, "skip": 0}))
