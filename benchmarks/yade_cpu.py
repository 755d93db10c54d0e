# Runs the peer harness's YADE script (../shared/peers/yade/bench_yade.py) unchanged and adds
# the CPU time of its timed window: the script times O.run(nsteps) between its second and
# third time.perf_counter() calls; a stand-in `time` module records time.process_time() (all
# of YADE's threads) at each of those calls. Prints the script's RESULT line, then
#   CPU cpu_s=<s> load1=<1-min load average before the timed window>
# usage: yade -j THREADS -n -x yade_cpu.py BENCH_YADE.py PACK.xyzr SCENE NSTEPS [VERLET_FRAC]
import os
import sys
import time as _time
import types

script = sys.argv[1]
marks = []


def _perf_counter():
    marks.append((_time.process_time(), os.getloadavg()[0]))
    return _time.perf_counter()


shim = types.ModuleType("time")
shim.__dict__.update({k: getattr(_time, k) for k in dir(_time) if not k.startswith("__")})
shim.perf_counter = _perf_counter
sys.argv = sys.argv[1:]
saved = sys.modules["time"]
sys.modules["time"] = shim
try:
    code = compile(open(script).read(), script, "exec")
    exec(code, {"__name__": "__main__", "__file__": script})
finally:
    sys.modules["time"] = saved
if len(marks) >= 3:  # t0 (before the warm-up), t1, t2 (around the timed run)
    print("CPU cpu_s=%.4f load1=%.2f" % (marks[2][0] - marks[1][0], marks[1][1]))
sys.stdout.flush()
