"""CPU cost of the client identification in a mission (issue 16, docs/theory.md "In the mission").

    python benchmarks/identification_cost.py [scenario] [duration_s] ['{"client": {...}}']

Flies the scenario (default hard/uncertain_client to 27 s: 5 s after its grasp) and prints, as
JSON, the process CPU time of the whole run, the post-grasp seconds, the CPU time per post-grasp
second of the pieces (the feed's hand-offs, which contain the controller's ``identify``, which
contains the estimates and the model/set blend updates ``_use_client``; the excitation's
references), their call counts, the mission loop's compiled and Python steps and the
identification metrics. Run it again with '{"client": {"identification": {"enabled": false}}}'
for the same mission without identification. CPU time, not wall time: the machine may be shared.
"""
import time, sys, json, numpy as np
from orbitgrasp.scenario import load_scenario
from orbitgrasp import mission
from orbitgrasp.control.unified import UnifiedController
from orbitgrasp.sensing import identification as idm
over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
sc = load_scenario(sys.argv[1] if len(sys.argv) > 1 else "hard/uncertain_client", over)
duration = float(sys.argv[2]) if len(sys.argv) > 2 else 27.0
acc = {"feed.at_step": 0.0, "identify": 0.0, "estimate": 0.0, "use_client": 0.0, "excitation": 0.0}
calls = {k: 0 for k in acc}
def wrap(obj, name, key):
    f = getattr(obj, name)
    def g(*a, **k):
        t = time.process_time(); r = f(*a, **k); acc[key] += time.process_time() - t; calls[key] += 1; return r
    setattr(obj, name, g)
wrap(idm.IdentificationFeed, "at_step", "feed.at_step")
wrap(UnifiedController, "identify", "identify")
wrap(idm.ClientIdentifier, "estimate", "estimate")
wrap(UnifiedController, "_use_client", "use_client")
wrap(idm.Excitation, "__call__", "excitation")
t0 = time.process_time(); w0 = time.perf_counter()
r = mission.run_mission(sc, duration=duration)
cpu = time.process_time() - t0; wall = time.perf_counter() - w0
m = r.metrics
post = duration - m["capture_time_s"]
print(json.dumps(dict(cpu_s=round(cpu, 2), wall_s=round(wall, 1), post_s=round(post, 2), per_post_s={k: round(v / post, 4) for k, v in acc.items()},
      calls=calls, loop=m["mission_loop"], compiled=m.get("compiled_loop_steps"), python=m.get("python_loop_steps"),
      ident={k: m.get(k) for k in idm.IDENTIFICATION_METRICS})))
