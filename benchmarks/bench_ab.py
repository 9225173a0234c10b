"""A/B: the benchmark cases (a)–(e) on the working tree and on a base commit, in one run.

Issue 18 ("performance does not regress"). The base commit (default ``1ca15e0``, the
commit before the kernel redesign) is checked out with ``git worktree add --detach`` in
a temporary directory (removed at the end). Each side runs in its own processes of this
interpreter with ``PYTHONPATH=<side>/src``, so it imports its own roboctrl (the child
checks ``roboctrl.__file__`` and prints it), with its own ``NUMBA_CACHE_DIR`` and
``ROBOCTRL_CACHE``; both sides run the same workload code (``_workloads.py``, public API
only). The sides alternate, base, new, base, new …, over ``--rounds`` rounds; each figure
is the best (least) time of a side over its rounds, each round the best of ``--repeats``
whole ``roboctrl.simulate`` calls (a case cheaper than 0.3 s / repeats takes more calls,
up to 0.3 s of them and at most 40):

(a) 2R computed torque, 10 s at 1 kHz RK4, one run;
(b) 1000 batched 2R runs of 2 s (robot-steps/s);
(c) UR5 (generated symbolic model) computed torque, 10 s;
(d) the first call in a fresh process: cold (empty cache directories, new ones every
    round) and warm (the same directories again);
(e) cost per RK4 step (2 s) of planar arms of 2 … 7 joints (generated models) and of the
    closed-form 2R.

A first, untimed pass per side fills its caches (derivations, generated code, compiled
loops; the two sides at once). Each case runs in its own process (a crash loses that case only). Prints JSON
lines, then a table with the ratio new/base of the wall times (for (b), base/new of
robot-steps/s) and of the CPU times (steadier under load; a batch's sums its threads), and
``WORSE`` where a ratio exceeds 1.10; the exit status is 1 then, or on an error.

    .venv/bin/python benchmarks/bench_ab.py [--base REV] [--new REV] [--rounds 3]
        [--repeats 5] [--quick] [--only a,b,c,d,e] [--max-joints 7]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
TOLERANCE = 1.10  # a time ratio new/base above this is flagged
T_SCALING = 2.0   # simulated seconds of each (e) run
MIN_SECONDS, MAX_CALLS = 0.3, 40  # a cheap case is called until 0.3 s, at most 40 times
NUMPY_SCALE = 10  # a case on the numpy path runs once over T / 10, its time scaled by 10


def emit(**kw):
    sys.stdout.write(json.dumps(kw) + "\n")  # one write: the warm-up threads share stdout
    sys.stdout.flush()


# ------------------------------------------------------------------------ child side --
def _time_loop(case, loop, T, repeats):
    """Best of ``repeats`` whole ``simulate`` calls of ``loop``; one JSON line.

    A loop that runs on the numpy path (a part without a compiled form) is timed once
    over ``T / NUMPY_SCALE`` and its time scaled back to ``T``: its figure says by how
    much it lost, at a bounded cost."""
    from _common import DT, best_of

    import roboctrl

    robot, law, q0 = loop
    first = roboctrl.simulate(robot, law, 0.01, q0)  # compile, or load from the cache
    backend = getattr(first, "backend", None)
    scale = NUMPY_SCALE if backend not in (None, "compiled") else 1

    def call():
        return roboctrl.simulate(robot, law, T / scale, q0, dt=DT)

    wall, cpu, res = best_of(call, 1)
    # a cheap case takes more calls (up to MIN_SECONDS of them, at most MAX_CALLS)
    calls = max(repeats, min(MAX_CALLS, int(MIN_SECONDS / wall))) if repeats > 1 else 1
    if calls > 1 and scale == 1:
        more = best_of(call, calls - 1)
        wall, cpu, res = min((wall, cpu, res), more, key=lambda x: x[0])
    batch = 1
    for k in getattr(res, "batch_shape", ()) or ():
        batch *= int(k)
    steps = (len(res.t) - 1) * batch  # robot-steps: member-steps of a batch
    loop_s = getattr(res, "wall_time", None)
    emit(ab="measure", case=case, wall_s=wall * scale, cpu_s=cpu * scale,
         calls=calls if scale == 1 else 1, steps=steps * scale, sim_time=T,
         loop_s=None if loop_s is None else loop_s * scale, backend=backend,
         scaled_from_sim_time=T / scale if scale > 1 else None,
         backend_reason=getattr(first, "backend_reason", None))


def child(a):
    import roboctrl

    src = (Path(a.root) / "src").resolve()
    here = Path(roboctrl.__file__).resolve()
    emit(ab="source", roboctrl_file=str(here), expected_under=str(src))
    if not here.is_relative_to(src):
        sys.exit(f"roboctrl came from {here}, not from {src}")
    import _workloads as W
    from _common import T_W2, T_W3

    cases = {
        "a": lambda: _time_loop("a", W.w2_2r(), T_W2, a.repeats),
        "b": lambda: _time_loop("b", W.w3_2r(), T_W3, a.repeats),
        "c": lambda: _time_loop("c", W.w2_ur5(), T_W2, a.repeats),
        "e": lambda: [_time_loop("e2cf", W.scaling_2r(), T_SCALING, a.repeats)] + [
            _time_loop(f"e{n}", W.scaling_generated(n), T_SCALING, a.repeats)
            for n in range(2, a.max_joints + 1)],
    }
    for key in a.only:
        if key in cases:
            try:
                cases[key]()
            except Exception as exc:  # noqa: BLE001 - reported, the other cases still run
                emit(ab="error", case=key, error=f"{type(exc).__name__}: {exc}")


# ----------------------------------------------------------------------- parent side --
def git(*args):
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


class Side:
    """One version of roboctrl: its tree, its warm cache directories, its figures."""

    def __init__(self, name, tree, rev, tmp):
        self.name, self.tree, self.rev = name, Path(tree), rev
        self.cache = Path(tmp) / f"cache-{name}"
        self.best: dict = {}   # case -> the line of its least wall time
        self.cpu: dict = {}    # case -> its least CPU time
        self.errors: list = []

    def env(self, cache=None):
        cache = Path(cache or self.cache)
        env = dict(os.environ, PYTHONPATH=str(self.tree / "src"),
                   NUMBA_CACHE_DIR=str(cache / "numba"), ROBOCTRL_CACHE=str(cache / "rc"))
        env.setdefault("OMP_NUM_THREADS", "1")
        return env

    def keep(self, rnd, line):
        line = dict(line, side=self.name, round=rnd)
        emit(**line)
        if rnd > 0 and line["ab"] == "measure":
            old = self.best.get(line["case"])
            if old is None or line["wall_s"] < old["wall_s"]:
                self.best[line["case"]] = line
            if line.get("cpu_s") is not None:
                self.cpu[line["case"]] = min(self.cpu.get(line["case"], line["cpu_s"]),
                                             line["cpu_s"])
        elif line["ab"] == "error":
            self.errors.append(line)

    def run_cases(self, a, rnd, repeats):
        """(a)-(c), (e) on the warm caches, each case in its own process (a crash loses
        only that case)."""
        for case in (c for c in a.only if c != "d"):
            cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--root",
                   str(self.tree), "--repeats", str(repeats), "--max-joints",
                   str(a.max_joints), "--only", case]
            p = subprocess.run(cmd, env=self.env(), cwd=self.cache.parent,
                               capture_output=True, text=True)
            for raw in p.stdout.splitlines():
                if raw.startswith("{"):
                    self.keep(rnd, json.loads(raw))
            if p.returncode:
                self.keep(rnd, dict(ab="error", case=case, error=f"exit status "
                                    f"{p.returncode}: {p.stderr.strip()[-2000:]}"))

    def first_calls(self, rnd):
        """(d): the probe in fresh processes, on new empty cache directories, then again."""
        from _workloads import run_probe

        with tempfile.TemporaryDirectory(dir=self.cache.parent) as cold:
            for label in ("cold", "warm"):
                try:
                    d, process_s = run_probe(self.env(cold), sys.executable)
                except subprocess.CalledProcessError as exc:
                    self.keep(rnd, dict(ab="error", case=f"d_{label}",
                                        error=exc.stderr.strip()[-2000:]))
                    return
                ok = Path(d["roboctrl_file"]).resolve().is_relative_to(
                    (self.tree / "src").resolve())
                self.keep(rnd, dict(ab="measure", case=f"d_{label}", backend="compiled",
                                    wall_s=d["first_single_s"],
                                    cpu_s=d.get("first_single_cpu_s"), process_s=process_s,
                                    import_s=d["import_s"], first_batch_s=d["first_batch_s"],
                                    first_other_law_s=d["first_other_law_s"],
                                    roboctrl_file=d["roboctrl_file"], source_ok=ok))
                if not ok:
                    self.keep(rnd, dict(ab="error", case=f"d_{label}",
                                        error=f"roboctrl from {d['roboctrl_file']}"))


ROWS = [("a", "(a) 2R computed torque, 10 s", "ms"),
        ("b", "(b) 1000 x 2 s batched 2R", "robot-steps/s"),
        ("c", "(c) UR5 computed torque, 10 s", "ms"),
        ("d_cold", "(d) first call, cold", "s"),
        ("d_warm", "(d) first call, warm", "s"),
        ("e2cf", "(e) 2 joints, Planar2R closed form", "ns/step")] + [
        (f"e{n}", f"(e) {n} joints, generated", "ns/step") for n in range(2, 8)]


def figure(line, unit):
    """The figure of a best line in the unit of its row."""
    wall = line["wall_s"]
    return {"ms": wall * 1e3, "s": wall, "robot-steps/s": line.get("steps", 0) / wall,
            "ns/step": wall / max(line.get("steps", 1), 1) * 1e9}[unit]


def _path(line):
    """How a best line ran: ``compiled``, or the numpy path (scaled, marked ``*``)."""
    if line.get("scaled_from_sim_time"):
        return f"{line.get('backend')}*"
    return str(line.get("backend") or "")


def _ratio(new, base):
    return None if new is None or base is None else new / base


def _flag(wall, cpu):
    """``WORSE`` when both times lost more than 10 %; which one when only one did (a wall
    time alone is suspect under load, a CPU time alone sums a batch's threads)."""
    if wall is None:
        return "MISSING"
    worse = [what for what, r in (("wall", wall), ("cpu", cpu)) if r is not None and
             r > TOLERANCE]
    return "" if not worse else "WORSE" if len(worse) == 2 or cpu is None else \
        f"WORSE ({worse[0]} only)"


def report(base, new, a, loads):
    """The summary lines and the table; returns the labels of the flagged rows."""
    table = []
    for case, label, unit in ROWS:
        b, n = base.best.get(case), new.best.get(case)
        if b is None and n is None:
            continue
        ratio = _ratio(n and n["wall_s"], b and b["wall_s"])
        cpu = _ratio(new.cpu.get(case), base.cpu.get(case))
        flag = _flag(ratio, cpu)
        fb, fn = (None if x is None else figure(x, unit) for x in (b, n))
        paths = "/".join(_path(x) if x else "-" for x in (b, n))
        emit(ab="summary", case=case, label=label, unit=unit, base=fb, new=fn,
             time_ratio_new_over_base=ratio, cpu_ratio_new_over_base=cpu, flag=flag or None,
             paths=paths)
        table.append((label, fb, fn, unit, ratio, cpu, flag, paths))
    print()
    print(f"base = {base.rev} ({base.tree}), new = {new.rev} ({new.tree}); best of "
          f"{a.repeats} calls x {a.rounds} rounds per side; load average (1, 5, 15 min) "
          f"at start {loads[0]}, at end {loads[1]}")
    print(f"{'case':<36} {'base':>10} {'new':>10}  {'unit':<13} {'new/base':>8} {'cpu':>6}  "
          f"{'path base/new':<18}")
    for label, fb, fn, unit, ratio, cpu, flag, paths in table:
        fb, fn = (f"{'-':>10}" if x is None else f"{x:10.3e}" if unit == "robot-steps/s"
                  else f"{x:10.4g}" for x in (fb, fn))
        r = f"{'-':>8}" if ratio is None else f"{ratio:8.3f}"
        c = f"{'-':>6}" if cpu is None else f"{cpu:6.3f}"
        print(f"{label:<36} {fb} {fn}  {unit:<13} {r} {c}  {paths:<18} {flag}")
    print("new/base: ratio of the best wall times (for (b): base/new of robot-steps/s); cpu: "
          f"of the best CPU times; WORSE: above {TOLERANCE:.2f}; *: numpy path, one call "
          f"over 1/{NUMPY_SCALE} of the time, scaled")
    seen = set()
    for side in (base, new):
        for err in side.errors:
            key = (side.name, err["case"], err["error"])
            if key not in seen:
                seen.add(key)
                print(f"error on {side.name} ({err['case']}, round {err['round']}): "
                      f"{err['error'][-400:]}")
    return [row[0] for row in table if row[6]]


def load(tag):
    one, five, fifteen = os.getloadavg()
    emit(ab="load", at=tag, load1=one, load5=five, load15=fifteen, cores=os.cpu_count())
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="1ca15e0", help="the base revision (default 1ca15e0)")
    ap.add_argument("--new", default=None, help="a revision instead of the working tree")
    ap.add_argument("--rounds", type=int, default=None, help="rounds per side (default 3)")
    ap.add_argument("--repeats", type=int, default=None, help="calls per round (default 5)")
    ap.add_argument("--max-joints", type=int, default=None, help="(e) up to n joints (7)")
    ap.add_argument("--only", default="a,b,c,d,e")
    ap.add_argument("--quick", action="store_true",
                    help="2 rounds of 3 calls, (e) up to 4 joints")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--root", help=argparse.SUPPRESS)
    a = ap.parse_args()
    a.only = [c.strip() for c in a.only.split(",") if c.strip()]
    a.rounds = a.rounds or (2 if a.quick else 3)
    a.repeats = a.repeats or (3 if a.quick else 5)
    a.max_joints = a.max_joints or (4 if a.quick else 7)
    if a.child:
        return child(a)
    t0 = time.perf_counter()
    loads = [load("start")]
    tmp = Path(tempfile.mkdtemp(prefix="roboctrl-ab-"))
    trees = []
    try:
        def checkout(name, rev):
            sha = git("rev-parse", "--verify", f"{rev}^{{commit}}")
            tree = tmp / f"tree-{name}"
            git("worktree", "add", "--detach", str(tree), sha)
            trees.append(tree)
            return Side(name, tree, sha[:10], tmp)

        base = checkout("base", a.base)
        if a.new is None:
            dirty = len(git("status", "--porcelain", "--untracked-files=no").splitlines())
            new = Side("new", REPO, f"working tree on {git('rev-parse', '--short', 'HEAD')}"
                       f" ({dirty} files changed)", tmp)
        else:
            new = checkout("new", a.new)
        sides = (base, new)
        emit(ab="setup", base=base.rev, base_tree=str(base.tree), new=new.rev,
             new_tree=str(new.tree), python=sys.executable, rounds=a.rounds,
             repeats=a.repeats, only=a.only, max_joints=a.max_joints)
        def warm(side):  # fill its caches: derivations, generated code, compiled loops
            w0 = time.perf_counter()
            side.run_cases(a, 0, 1)
            return time.perf_counter() - w0

        with ThreadPoolExecutor(len(sides)) as pool:  # untimed: both sides at once
            for side, seconds in zip(sides, pool.map(warm, sides)):
                emit(ab="warmup", side=side.name, seconds=seconds)
        for rnd in range(1, a.rounds + 1):
            for side in sides:
                side.run_cases(a, rnd, a.repeats)
                if "d" in a.only:
                    side.first_calls(rnd)
        loads.append(load("end"))
        flagged = report(base, new, a, loads)
    finally:
        for tree in trees:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                            str(tree)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    emit(ab="done", seconds=time.perf_counter() - t0, worse=flagged)
    return 1 if flagged or base.errors or new.errors else 0


if __name__ == "__main__":
    sys.exit(main())
