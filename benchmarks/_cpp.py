"""Build and run the compiled peers (``benchmarks/cpp/``): Pinocchio and MuJoCo.

Not a test and not part of the package. ``w2_pinocchio.cpp`` is W2 (and W3) as a C++ user
of Pinocchio writes it: a fixed-step RK4 loop around ``pinocchio::rnea`` (the law) and
``pinocchio::aba`` (the plant), or ``crba`` + ``nonLinearEffects`` + Pinocchio's Cholesky;
the algorithms are Pinocchio's header templates instantiated in that file, compiled with
:data:`CXXFLAGS` (``-O3 -march=native -DNDEBUG``). ``urdf_plain.cpp`` parses the URDF with
Pinocchio's parser library of the wheel and prints the joints as numbers, which the timed
program reads (a process of its own: see its header). ``w2_mujoco.c`` is W2 through MuJoCo's
C API: ``mj_step`` (RK4) with the law as a C ``mjcb_control``, built with the same flags
against the headers and ``libmujoco`` of the ``mujoco`` wheel.

Headers and libraries come from the ``cmeel.prefix`` of the interpreter running this module
(the ``pin`` wheel; Eigen from ``cmeel-eigen`` and the URDF headers from
``cmeel-urdfdom-headers``, both in ``requirements-peers.txt``, or from ``/usr/include``).
A build is cached in ``build/bench-cpp/<program>-<hash>/``, keyed by a SHA-256 of the
sources, the compile lines (flags, header and library paths) and the compiler's version:
Pinocchio's build takes minutes of CPU (its templates), an unchanged source reuses it.

    .venv-bench/bin/python benchmarks/_cpp.py [--force]     # build both (make bench-cpp)
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SRC = HERE / "cpp"
SOURCES = ("w2_pinocchio.cpp", "urdf_plain.cpp")
CACHE = HERE.parent / "build" / "bench-cpp"
CXX = os.environ.get("CXX", "g++")
#: the timed program's flags (also the label of its rows)
CXXFLAGS = ("-std=c++17", "-O3", "-march=native", "-DNDEBUG", "-fopenmp")
#: the URDF loader: the wheel's own defaults (no -march), so its layout matches the libraries
LOADER_FLAGS = ("-std=c++17", "-O2", "-DNDEBUG", "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
                "-DPINOCCHIO_WITH_URDFDOM", "-DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3",
                "-DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0",
                "-DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0")
#: what Pinocchio's CMake target adds to every user's compile line
DEFINES = ("-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
           "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12")
LOADER_LIBS = ("-lpinocchio_parsers", "-lpinocchio_default", "-lurdfdom_model")


class Unavailable(RuntimeError):
    """The compiled peer cannot be built here (the message says why)."""


def label() -> str:
    """How the rows of this peer name their build."""
    return f"C++ ({CXX} {' '.join(f for f in CXXFLAGS if f != '-std=c++17')})"


def prefix() -> tuple[Path, list[str]]:
    """The ``cmeel.prefix`` of this interpreter and the include flags, or :class:`Unavailable`."""
    pre = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix"
    inc = pre / "include"
    if not (inc / "pinocchio" / "multibody.hpp").is_file():
        raise Unavailable(f"no Pinocchio headers in {inc} (the pin wheel)")
    flags = [f"-I{inc}"]
    for sub, probe, what in (("eigen3", "Eigen/Core", "Eigen (cmeel-eigen)"),
                             ("urdfdom_headers", "urdf_model/model.h",
                              "the URDF headers (cmeel-urdfdom-headers)")):
        if (inc / sub / probe).is_file():
            flags.append(f"-I{inc / sub}")
        elif Path("/usr/include", sub, probe).is_file():
            flags.append(f"-I/usr/include/{sub}")
        else:
            raise Unavailable(f"{what} not found in {inc / sub} nor /usr/include/{sub}")
    flags.append(f"-I{inc / 'urdfdom'}")
    return pre, flags


def _compiler_version() -> str:
    if shutil.which(CXX) is None:
        raise Unavailable(f"no C++ compiler ({CXX}) on PATH")
    return subprocess.run([CXX, "--version"], capture_output=True, text=True).stdout


def _mujoco_paths() -> tuple[Path, Path]:
    """The ``include`` folder and ``libmujoco.so.*`` of the importable mujoco wheel."""
    try:
        import mujoco
    except ImportError as exc:
        raise Unavailable(f"mujoco is not importable here ({exc})") from None
    root = Path(mujoco.__file__).parent
    libs = sorted(root.glob("libmujoco.so*"))
    if not (root / "include" / "mujoco" / "mujoco.h").is_file() or not libs:
        raise Unavailable(f"the mujoco wheel at {root} has no include/mujoco/mujoco.h or "
                          f"libmujoco.so")
    return root / "include", libs[-1]


def _commands(program: str, out: Path) -> tuple[list[list[str]], tuple[str, ...]]:
    """The compile lines of ``program`` writing into ``out``, and its sources."""
    if program == "pinocchio":
        pre, incs = prefix()
        lib = pre / "lib"
        return [
            [CXX, *CXXFLAGS, *DEFINES, *incs, str(SRC / "w2_pinocchio.cpp"), "-o",
             str(out / "w2_pinocchio")],
            [CXX, *LOADER_FLAGS, *DEFINES, *incs, str(SRC / "urdf_plain.cpp"), "-o",
             str(out / "urdf_plain"), f"-L{lib}", f"-Wl,-rpath,{lib}", *LOADER_LIBS],
        ], SOURCES
    if program == "mujoco":
        inc, lib = _mujoco_paths()
        flags = [f for f in CXXFLAGS if f not in ("-std=c++17", "-fopenmp")]
        return [[CXX, "-x", "c", "-std=c11", *flags, "-D_POSIX_C_SOURCE=200809L", f"-I{inc}",
                 str(SRC / "w2_mujoco.c"), "-x", "none", "-o", str(out / "w2_mujoco"),
                 str(lib), f"-Wl,-rpath,{lib.parent}", "-lm"]], ("w2_mujoco.c",)
    raise ValueError(f"program: 'pinocchio' or 'mujoco', not {program!r}")


def build(program: str = "pinocchio", force: bool = False, log=None) -> Path:
    """The folder of ``program``'s executables (``pinocchio``: ``w2_pinocchio`` and
    ``urdf_plain``; ``mujoco``: ``w2_mujoco``), built unless cached, or :class:`Unavailable`."""
    placeholder = "@OUT@"
    cmds, sources = _commands(program, Path(placeholder))
    h = hashlib.sha256(program.encode() + b"\0" + _compiler_version().encode())
    for name in sources:
        h.update(name.encode() + b"\0" + (SRC / name).read_bytes())
    for c in cmds:
        h.update("\0".join(c).encode() + b"\1")
    out = CACHE / f"{program}-{h.hexdigest()[:16]}"
    if (out / "build.json").is_file() and not force:
        return out
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one build at a time (make -j, two scripts)
        if (out / "build.json").is_file() and not force:
            return out
        tmp = Path(tempfile.mkdtemp(prefix="build-", dir=CACHE))
        cmds = [[a.replace(placeholder, str(tmp)) for a in c] for c in cmds]
        if log:
            log(f"building the compiled {program} peer (cached after): "
                + " && ".join(" ".join(c) for c in cmds))
        procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True) for c in cmds]  # both cores
        errors = [(c, p.communicate()[0]) for c, p in zip(cmds, procs) if p.wait() != 0]
        if errors:
            shutil.rmtree(tmp, ignore_errors=True)
            c, text = errors[0]
            raise Unavailable(f"the build failed: {' '.join(c[:2])} … {c[-1]}: "
                              + " ".join(text.strip().splitlines()[-3:]))
        (tmp / "build.json").write_text(json.dumps({"commands": cmds}, indent=1))
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    return out


def run(folder: Path, mode: str, urdf: Path, gravity, q0, **opts) -> list[dict]:
    """The JSON lines of ``w2_pinocchio MODE`` (``opts`` become ``--key value``)."""
    args = [str(folder / "w2_pinocchio"), mode, "--urdf", str(urdf),
            "--gravity", ",".join(repr(float(g)) for g in gravity),
            "--q0", ",".join(repr(float(x)) for x in q0)]
    for key, value in opts.items():
        if isinstance(value, (list, tuple)):
            value = ",".join(str(v) for v in value)
        args += [f"--{key.replace('_', '-')}", str(value)]
    proc = subprocess.run(args, capture_output=True, text=True)
    lines = [json.loads(s) for s in proc.stdout.splitlines() if s.startswith("{")]
    bad = [d for d in lines if d.get("event") == "error"]
    if proc.returncode != 0 or bad:
        raise RuntimeError(f"{args[0]} {mode}: " + (bad[0]["error"] if bad else
                                                    proc.stderr.strip()[-300:]))
    return lines


def run_mujoco(folder: Path, model: Path, gravity, q0, T, dt, kp, kd, repeats) -> dict:
    """The JSON line of ``w2_mujoco``."""
    args = [str(folder / "w2_mujoco"), str(model), ",".join(repr(float(g)) for g in gravity),
            ",".join(repr(float(x)) for x in q0), *(repr(float(x)) for x in (T, dt, kp, kd)),
            str(int(repeats))]
    proc = subprocess.run(args, capture_output=True, text=True)
    lines = [json.loads(s) for s in proc.stdout.splitlines() if s.startswith("{")]
    if proc.returncode != 0 or not lines or lines[-1].get("event") != "w2":
        raise RuntimeError(f"{args[0]}: " + (lines[-1].get("error", "") if lines else
                                             proc.stderr.strip()[-300:]))
    return lines[-1]


if __name__ == "__main__":
    status = 0
    for name in ("pinocchio", "mujoco"):
        try:
            print(name, build(name, "--force" in sys.argv[1:], log=print))
        except Unavailable as exc:
            print(f"{name}: unavailable: {exc}")
            status = 1
    sys.exit(status)
