"""Run ``bench_best.py`` once and write ``benchmarks/RESULTS.md`` from that one run.

Every ratio of the table comes from figures of the same run (same process, same load); the
header carries the CPU model, the versions of roboctrl and of every peer, and the load
average at the start and at the end (a load above ≈ 0.5 on this 2-core machine makes the
figures unreliable, and the table says so). The raw JSON lines go to
``build/bench-results.jsonl``.

    .venv-bench/bin/python benchmarks/results.py [--quick] [--only a,b,c] [--from FILE]
        [--out benchmarks/RESULTS.md]

``make bench-peers`` runs it in the benchmarks' own environment (``.venv-bench``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RAW = HERE.parent / "build" / "bench-results.jsonl"

#: (case, quantity, target, how the run's figure is found) of benchmarks/README.md
CASES = {
    "a": "(a) 2R computed torque (W2), 10 s at 1 kHz, RK4",
    "b": "(b) 1000 batched 2R loops (W3), 2 s each; numpy batch at other sizes (W4)",
    "c": "(c) UR5 computed torque (W2), 10 s at 1 kHz, RK4",
}


def run_bench(args: list[str]) -> list[dict]:
    RAW.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    rows = []
    with open(RAW, "w") as raw:
        proc = subprocess.Popen([sys.executable, str(HERE / "bench_best.py"), *args],
                                stdout=subprocess.PIPE, text=True, env=env)
        for line in proc.stdout:
            print(line, end="", flush=True)
            raw.write(line)
            if line.startswith("{"):
                rows.append(json.loads(line))
        if proc.wait() != 0:
            raise SystemExit(f"bench_best.py exited with {proc.returncode} (raw lines in {RAW})")
    return rows


def fmt_time(s):
    if s is None:
        return "—"
    return f"{s * 1e3:.3g} ms" if s < 1.0 else f"{s:.3g} s"


def fmt(x, spec=".2g"):
    return "—" if x is None else format(x, spec)


def table(rows: list[dict], case: str) -> list[str]:
    out = ["| tool | version | what it is | wall | CPU | final error (tracking / vs exact) "
           "| figure | ratio, wall (CPU), this run |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r.get("case") != case or r.get("event"):
            continue
        what = r.get("method", "")
        if r.get("threads") and "thread" not in what:
            what += f", {r['threads']} thread(s)"
        if r.get("batch") and r.get("workload") in ("W3", "W4"):
            what = f"B = {r['batch']}: {what}"
        if "status" in r:
            out.append(f"| {r.get('tool')} | {r.get('version') or '—'} | {what} | "
                       f"{r['status']} | | | | |")
            continue
        err = r.get("final_err", r.get("max_final_err"))
        errs = fmt(err) + (f" / {fmt(r['exact_err'])}" if "exact_err" in r else "")
        figure = (f"{r['robot_steps_per_s']:.3g} robot-steps/s" if "robot_steps_per_s" in r
                  else f"{r['sim_time']:g} s simulated")
        if "ratio_peer_over_roboctrl" in r:
            ratio = (f"peer / roboctrl = **{r['ratio_peer_over_roboctrl']:.3g}** "
                     f"(CPU {r['ratio_cpu_peer_over_roboctrl']:.3g})")
        elif "ratio_roboctrl_over_peer" in r:
            ratio = f"roboctrl / peer = **{r['ratio_roboctrl_over_peer']:.3g}**"
            if "ratio_cpu_roboctrl_over_peer" in r:
                ratio += f" (CPU {r['ratio_cpu_roboctrl_over_peer']:.3g})"
            if "ratio_against_roboctrl_threads" in r:
                ratio += f" (roboctrl on {r['ratio_against_roboctrl_threads']} thread(s))"
            if "roboctrl_1thread_robot_steps_per_s" in r:
                ratio += (f" (roboctrl 1 thread at the same B: "
                          f"{r['roboctrl_1thread_robot_steps_per_s']:.3g} robot-steps/s)")
        elif "ratio_over_lane_loop" in r:
            ratio = f"this / lane loop = **{r['ratio_over_lane_loop']:.3g}**"
        elif "ratio_reuse_off_over_on" in r:
            ratio = f"reuse off / on = **{r['ratio_reuse_off_over_on']:.3g}**"
        else:
            ratio = ""
        out.append(f"| {r.get('tool')} | {r.get('version') or '—'} | {what} | "
                   f"{fmt_time(r.get('wall_s'))} | {fmt_time(r.get('cpu_s'))} | {errs} | "
                   f"{figure} | {ratio} |")
    return out


def best(rows, case, tool, pred=lambda r: True):
    cand = [r for r in rows if r.get("case") == case and r.get("tool") == tool
            and "wall_s" in r and "status" not in r and pred(r)]
    return min(cand, key=lambda r: r["wall_s"]) if cand else None


def targets(rows: list[dict]) -> list[str]:
    """The targets of the loops against this run's figures (✓ / ✗, or — when missing)."""
    out = []

    def line(text, ok):
        out.append(f"- {text}: {'—' if ok is None else ('✓' if ok else '✗')}")

    ours_a = best(rows, "a", "roboctrl")
    cpp_a = best(rows, "a", "pinocchio", lambda r: "C++" in r.get("method", ""))
    if ours_a:
        line(f"(a) 2R ≤ 3.5 ms per 10 s: {fmt_time(ours_a['wall_s'])} for "
             f"{ours_a['sim_time']:g} s",
             ours_a["wall_s"] <= 3.5e-3 * ours_a["sim_time"] / 10 if ours_a else None)
        line(f"(a) ≥ 10× the C++ Pinocchio RK4 loop: "
             f"{fmt(cpp_a and cpp_a['wall_s'] / ours_a['wall_s'], '.3g')}×",
             cpp_a and cpp_a["wall_s"] / ours_a["wall_s"] >= 10)
    np_b = next((r for r in rows if r.get("case") == "b" and r.get("workload") == "W3"
                 and r.get("tool") == "numpy" and "status" not in r), None)
    for record in ("every sample", "summary"):
        ours_b = [r for r in rows if r.get("case") == "b" and r.get("tool") == "roboctrl"
                  and r.get("record", "every sample") == record and "robot_steps_per_s" in r]
        if not ours_b:
            continue
        top = max(ours_b, key=lambda r: r["robot_steps_per_s"])
        what = ("every sample stored" if record == "every sample"
                else "summary_only, final states as the peers")
        line(f"(b) ≥ 5·10⁷ robot-steps/s on 2 cores ({what}): "
             f"{top['robot_steps_per_s']:.3g} ({top['threads']} thread(s))",
             top["robot_steps_per_s"] >= 5e7)
        line(f"(b) ≥ 30× the numpy batch at B = {top['batch']} ({what}): "
             f"{fmt(np_b and top['robot_steps_per_s'] / np_b['robot_steps_per_s'], '.3g')}×",
             np_b and top["robot_steps_per_s"] / np_b["robot_steps_per_s"] >= 30)
    off = best(rows, "c", "roboctrl", lambda r: r.get("reuse") is False)
    cpp_c = best(rows, "c", "pinocchio", lambda r: "C++" in r.get("method", ""))
    if off:
        line(f"(c) UR5 ≤ 30 ms per 10 s with the reuse off: {fmt_time(off['wall_s'])} for "
             f"{off['sim_time']:g} s",
             off["wall_s"] <= 30e-3 * off["sim_time"] / 10)
        line(f"(c) ≥ 4× the C++ Pinocchio RK4 loop: "
             f"{fmt(cpp_c and cpp_c['wall_s'] / off['wall_s'], '.3g')}×",
             cpp_c and cpp_c["wall_s"] / off["wall_s"] >= 4)
    return out


def render(rows: list[dict]) -> str:
    start = next((r for r in rows if r.get("event") == "start"), {})
    end = next((r for r in rows if r.get("event") == "end"), {})
    la0, la1 = start.get("loadavg"), end.get("loadavg")
    loaded = any(x is not None and x[0] > 0.5 for x in (la0, la1))
    vers = ", ".join(f"{k} {v}" for k, v in (start.get("versions") or {}).items() if v)
    lines = ["# Benchmark results: roboctrl beside every peer at its best", "",
             "Written by `benchmarks/results.py` (`make bench-peers`) from one run of "
             "`benchmarks/bench_best.py`: every ratio below is between figures of that run. "
             "Do not edit by hand. What each row is: `benchmarks/README.md`.", ""]
    if start.get("quick"):
        lines += ["**Smoke run (`--quick`: shortened runs, fewer repeats) — not figures.**", ""]
    if loaded:
        lines += [f"**The machine was loaded (load average {la0 and la0[0]:.2f} at the start, "
                  f"{la1 and la1[0]:.2f} at the end): these figures are not reliable; rerun "
                  f"on a quiet machine.**", ""]
    lines += [f"- date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
              f"- CPU: {start.get('cpu')} ({start.get('cores')} cores), Python "
              f"{start.get('python')}, OMP_NUM_THREADS={start.get('omp')}",
              f"- roboctrl: git {start.get('roboctrl_git')}",
              f"- versions: {vers}",
              f"- load average (1, 5, 15 min) at start: {la0}, at end: {la1}", ""]
    for case, title in CASES.items():
        if any(r.get("case") == case for r in rows):
            lines += [f"## {title}", "", *table(rows, case), ""]
    lines += ["## Targets against this run", "", *targets(rows), ""]
    logs = [r["message"] for r in rows if r.get("event") == "log"]
    if logs:
        lines += ["## Notes of the run", "", *[f"- {m}" for m in logs], ""]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="a,b,c")
    ap.add_argument("--from", dest="src", help="render from these JSON lines, no run")
    ap.add_argument("--out", default=str(HERE / "RESULTS.md"))
    a = ap.parse_args()
    if a.src:
        rows = [json.loads(s) for s in Path(a.src).read_text().splitlines() if s.startswith("{")]
    else:
        rows = run_bench((["--quick"] if a.quick else []) + ["--only", a.only])
    Path(a.out).write_text(render(rows))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
