"""Health latency of `pdwlab serve` while two submissions of N seeds run.

    python3 tools/hostile/health_under_submission.py target/release/pdwlab 8772 1000

Starts a server on a fresh data directory, posts the forward study with N
seeds (one condition) twice at once, polls /api/health every 20 ms
meanwhile, and prints the submissions' status and the largest and median
health latency.
"""
import json, os, subprocess, sys, threading, time, urllib.request
binary, port, nseeds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
d = f"/tmp/pdwlab-health-{port}"; subprocess.run(["rm","-rf",d])
p = subprocess.Popen([binary,"serve","--data",d,"--bind",f"127.0.0.1:{port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
time.sleep(1.5)
tok = open(f"{d}/tokens/submit").read().strip()
base = f"http://127.0.0.1:{port}"
body = json.dumps({"definition": open(os.path.join(os.path.dirname(__file__), "..", "..", "experiments", "forward.toml")).read(), "scale": "smoke",
                   "conditions": ["flat"], "seeds": list(range(nseeds))}).encode()
res = {}
def submit():
    t = time.time()
    req = urllib.request.Request(base + "/api/studies", data=body, method="POST",
        headers={"Authorization": "Bearer " + tok, "Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req) as r: res["status"] = r.status
    except urllib.error.HTTPError as e: res["status"] = e.code; res["err"] = e.read()[:200]
    res["t"] = time.time() - t
th = [threading.Thread(target=submit) for _ in range(2)]
for x in th: x.start()
lat = []
while any(x.is_alive() for x in th):
    t = time.time(); urllib.request.urlopen(base + "/api/health").read(); lat.append(time.time() - t); time.sleep(0.02)
for x in th: x.join()
print(f"{binary}: 2 × {nseeds} seeds: status {res['status']} {res.get('err','')}, submit {res['t']:.2f} s; health max {max(lat)*1000:.0f} ms, median {sorted(lat)[len(lat)//2]*1000:.0f} ms over {len(lat)}")
p.terminate()
