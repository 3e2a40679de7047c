"""60x120 benchmark with and without --live (a client polling like the page: state.json every
0.25 s, frame.png when it changes), back to back, three rounds:

    python benchmarks/live_overhead.py RESULT.json
"""
import json, os, re, subprocess, sys, tempfile, threading, time, urllib.request
from pathlib import Path

def run(live: bool, out: Path):
    cmd = [sys.executable, "-m", "rti_taichi", "run", "--quiet", "-o", str(out), "--overwrite"]
    if live:
        cmd += ["--live", "--port", "0", "--live-linger", "0"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    polls = frames = 0
    stop = threading.Event()
    def client(url):
        nonlocal polls, frames
        last = None
        while not stop.is_set():
            try:
                s = json.loads(urllib.request.urlopen(url + "state.json", timeout=5).read())
                polls += 1
                if s.get("frame") != last:
                    urllib.request.urlopen(url + "frame.png", timeout=5).read(); frames += 1
                    last = s.get("frame")
            except Exception:
                pass
            time.sleep(0.25)
    t = None
    for line in proc.stderr:
        m = re.search(r"live view on (http://\S+/)", line)
        if m and t is None:
            t = threading.Thread(target=client, args=(m.group(1),), daemon=True); t.start()
    proc.wait(); stop.set()
    s = json.loads((out / "summary.json").read_text())
    return s["wall_s"], polls, frames

res = []
with tempfile.TemporaryDirectory() as tmp:
    for rep in range(3):
        for live in (False, True):
            w, p, f = run(live, Path(tmp) / f"r{rep}{live}")
            res.append({"live": live, "wall_s": w, "polls": p, "frames_fetched": f,
                        "load": os.getloadavg()[0]})
            print(res[-1], flush=True)
Path(sys.argv[1]).write_text(json.dumps(res, indent=2) + "\n")
