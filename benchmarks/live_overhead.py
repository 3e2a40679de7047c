"""The 60x120 benchmark with and without --live, back to back (issue 18, item 3).

    python benchmarks/live_overhead.py RESULT.json [--rounds N]

Each round runs: without --live, with --live (a client polling like the page: state.json
every 0.25 s, frame.png whenever the frame counter moves), and without --live again.  The
two runs without --live of a round are an A/A pair: identical code, so their difference is
the machine's own run-to-run noise, against which the with/without difference is read.
Prints every run with the load, then per round with/without (against the mean of the
round's two runs without; wall time of the run loop and CPU time of the process) and A/A,
and the means.  The run with --live also reports its server threads' own CPU time
(LiveView.cost, the line the view prints when it closes): what watching takes from the
machine, measured on the threads' own clocks, so without the run-to-run noise of the
wall times.
"""
import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path


def run(live: bool, out: Path) -> dict:
    cmd = [sys.executable, "-m", "rti_taichi", "run", "--quiet", "-o", str(out), "--overwrite"]
    if live:
        cmd += ["--live", "--port", "0", "--live-linger", "0"]
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    counts = {"polls": 0, "frames_fetched": 0}
    stop = threading.Event()

    def client(url: str) -> None:
        last = None
        while not stop.is_set():
            try:
                state = json.loads(urllib.request.urlopen(url + "state.json", timeout=5).read())
                counts["polls"] += 1
                if state.get("frame") != last:
                    urllib.request.urlopen(url + "frame.png", timeout=5).read()
                    counts["frames_fetched"] += 1
                    last = state.get("frame")
            except OSError:      # the server going away at the end of the run
                pass
            time.sleep(0.25)

    reader = None
    for line in proc.stderr:
        m = re.search(r"live view on (http://\S+/)", line)
        if m and reader is None:
            reader = threading.Thread(target=client, args=(m.group(1),), daemon=True)
            reader.start()
        m = re.search(r"live view closed: (\d+) requests served in ([0-9.]+) s of CPU", line)
        if m:   # the server threads' own CPU time (LiveView.cost), not the machine's noise
            counts["requests"], counts["server_cpu_s"] = int(m.group(1)), float(m.group(2))
    proc.wait()
    stop.set()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = json.loads((out / "summary.json").read_text())
    # wall_s: the run loop's wall time (summary.json); cpu_s: the whole process's CPU time,
    # its server threads and the video encoder included (the polling client is not)
    return {"live": live, "wall_s": summary["wall_s"], "cpu_s": round(cpu, 2),
            "load_before": round(load, 2), **counts}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    rows, rounds = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            trio = [run(live, Path(tmp) / f"r{k}_{j}") for j, live in enumerate((False, True, False))]
            for r in trio:
                print(r, flush=True)
            rows += trio
            base = (trio[0]["wall_s"] + trio[2]["wall_s"]) / 2
            cpu_base = (trio[0]["cpu_s"] + trio[2]["cpu_s"]) / 2
            if "server_cpu_s" not in trio[1]:     # a figure missing is not a zero
                raise SystemExit("the run with --live printed no 'live view closed' line")
            rounds.append({"server_cpu_over_wall": trio[1]["server_cpu_s"] / trio[1]["wall_s"],
                           "with_over_without": trio[1]["wall_s"] / base - 1,
                           "a_over_a": trio[2]["wall_s"] / trio[0]["wall_s"] - 1,
                           "cpu_with_over_without": trio[1]["cpu_s"] / cpu_base - 1})
    for k, r in enumerate(rounds):
        print(f"round {k + 1}: with --live {100 * r['with_over_without']:+.1f} %, "
              f"A/A {100 * r['a_over_a']:+.1f} %; CPU time with --live "
              f"{100 * r['cpu_with_over_without']:+.1f} %; the server's own CPU "
              f"{100 * r['server_cpu_over_wall']:.2f} % of the run's wall time")
    live = [r["wall_s"] for r in rows if r["live"]]
    plain = [r["wall_s"] for r in rows if not r["live"]]
    print(f"means: without {statistics.mean(plain):.2f} s ({len(plain)} runs), with "
          f"{statistics.mean(live):.2f} s ({len(live)} runs), "
          f"{100 * (statistics.mean(live) / statistics.mean(plain) - 1):+.1f} %; "
          f"A/A spread {100 * min(r['a_over_a'] for r in rounds):+.1f} .. "
          f"{100 * max(r['a_over_a'] for r in rounds):+.1f} %")
    Path(args.result).write_text(json.dumps({"runs": rows, "rounds": rounds}, indent=2) + "\n")


if __name__ == "__main__":
    main()
