"""The memory burst of issue 15 against a running `aranet serve` (benches/memory-burst.sh).

BODIES concurrent JSON bodies of POINTS points each (over the default 2,000,000-point limit:
every one is refused, with 413 or 429), while the server's resident size is sampled every
20 ms. Then the resident size 1 s and 10 s after the burst, and a normal completion's
inference time warm and after a 5 s pause (the page-fault cost D10 measured). One JSON line
on stdout.
"""

import http.client
import json
import statistics
import sys
import threading
import time

host, port, pid = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
bodies, points = int(sys.argv[4]), int(sys.argv[5])


def rss_mib():
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def post(path, body, content_type="application/json"):
    c = http.client.HTTPConnection(host, port, timeout=600)
    try:
        c.request("POST", path, body=body, headers={"content-type": content_type})
        r = c.getresponse()
        return r.status, r.read()
    except (ConnectionError, http.client.HTTPException) as e:
        return type(e).__name__, b""
    finally:
        c.close()


def small_completion_ms():
    import math
    n = 1024
    pts = []
    for i in range(n):
        y = 1 - 2 * (i + 0.5) / n
        r = math.sqrt(1 - y * y)
        t = math.pi * (3 - math.sqrt(5)) * i
        if y < 0:
            pts.append([50 * r * math.cos(t), 50 * y, 50 * r * math.sin(t)])
    status, body = post("/v1/complete", json.dumps({"points": pts}).encode())
    assert status == 200, (status, body[:200])
    return json.loads(body)["timing_ms"]["inference"]


# One point's text is ~30 bytes, like a scanner's millimetres with 4 decimals.
point = "[1234.5678,-234.5678,34.5678],"
body = ('{"points": [' + point * (points - 1) + point[:-1] + "]}").encode()
warm = [small_completion_ms() for _ in range(5)]
idle = rss_mib()
samples = []
done = threading.Event()


def sample():
    while not done.is_set():
        samples.append(rss_mib())
        time.sleep(0.02)


sampler = threading.Thread(target=sample)
sampler.start()
results = [None] * bodies
started = time.monotonic()


def send(i):
    t0 = time.monotonic()
    status, _ = post("/v1/complete", body)
    results[i] = (status, round(time.monotonic() - t0, 2))


threads = [threading.Thread(target=send, args=(i,)) for i in range(bodies)]
for t in threads:
    t.start()
for t in threads:
    t.join()
burst_s = time.monotonic() - started
done.set()
sampler.join()
time.sleep(1)
after_1s = rss_mib()
time.sleep(9)
after_10s = rss_mib()
time.sleep(5)
after_pause = small_completion_ms()
print(json.dumps({
    "bodies": bodies, "body_mb": round(len(body) / 1e6, 1),
    "statuses": sorted(str(s) for s, _ in results),
    "seconds": sorted(s for _, s in results), "burst_s": round(burst_s, 1),
    "idle_mib": round(idle), "peak_mib": round(max(samples)), "after_1s_mib": round(after_1s),
    "after_10s_mib": round(after_10s),
    "inference_warm_ms": round(statistics.median(warm), 1),
    "inference_after_pause_ms": round(after_pause, 1),
}))
