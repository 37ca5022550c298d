"""Shared benchmark helpers: timing, machine description, RESULTS.md sections (host)."""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
RESULTS = HERE / "RESULTS.md"
PREAMBLE = "# Benchmark results\n\nMade by the scripts in this folder (`python -m benchmarks`); do not edit by hand.\n"


def timeit(fn, repeat: int = 5) -> float:
    """Median wall time of ``fn()`` in seconds; ``fn`` must block until its result is ready."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def cpu_model() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def versions() -> str:
    import jax
    import jaxlib
    import numpy
    import optimistix

    return (
        f"Python {platform.python_version()}, jax {jax.__version__}, jaxlib {jaxlib.__version__}, "
        f"optimistix {optimistix.__version__}, numpy {numpy.__version__}"
    )


def machine() -> str:
    return f"{os.cpu_count()} cores, {cpu_model()}; {versions()}; {datetime.date.today().isoformat()}"


def _read() -> str:
    return RESULTS.read_text() if RESULTS.exists() else PREAMBLE


def write_section(title: str, body: str) -> None:
    """Replace (or append) the ``## title`` section of RESULTS.md with ``body``."""
    text = _read()
    block = f"## {title}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: block + "\n", text)
    else:
        text = text.rstrip() + "\n\n" + block
    RESULTS.write_text(text.rstrip() + "\n")


def write_header(extra: str = "") -> None:
    """Replace everything before the first ``## `` section with the title, machine and date."""
    text = _read()
    cut = re.search(r"^## ", text, re.M)
    rest = text[cut.start():] if cut else ""
    head = (
        PREAMBLE
        + f"\nMachine: {os.cpu_count()} cores, {cpu_model()}.\n\nVersions: {versions()}.\n\n"
        + f"Date: {datetime.date.today().isoformat()}.\n"
        + (f"\n{extra.strip()}\n" if extra.strip() else "")
    )
    RESULTS.write_text(head + ("\n" + rest if rest else ""))


def lattice_mesh(n_triangles: float, seed: int = 0):
    """A jittered-lattice Delaunay mesh of about ``n_triangles`` triangles, vertices shuffled."""
    from scipy.spatial import Delaunay

    from meshopt_jax._mesh import Mesh

    rng = np.random.default_rng(seed)
    k = int(np.sqrt(n_triangles / 2)) + 1
    gx, gz = np.meshgrid(np.arange(k, dtype=float), np.arange(k, dtype=float))
    pts = np.c_[gx.ravel(), gz.ravel()] + rng.uniform(-0.3, 0.3, (k * k, 2))
    pts = pts[rng.permutation(len(pts))] * 10.0
    tri = Delaunay(pts).simplices
    return Mesh(pts, tri[rng.permutation(len(tri))], orient=True)


def maxrss_mb() -> float:
    """Peak resident memory of this process in MB.

    Linux's ``getrusage(RUSAGE_SELF).ru_maxrss`` survives ``fork`` + ``exec``, so a worker
    started from a big benchmark process would report its parent's peak; ``VmHWM`` of
    /proc/self/status is the high-water mark of this process's own address space. Falls
    back to getrusage (kB on Linux) elsewhere.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_worker(module: str, args: list[str], timeout: float | None = None) -> dict:
    """Run ``python -m module args`` in a fresh process; it prints one JSON line last."""
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", str(HERE.parent))
    proc = subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout, env=env, cwd=HERE.parent
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        return {"error": (proc.stderr or proc.stdout)[-2000:].strip() or f"exit {proc.returncode}"}
    return json.loads(lines[-1])


def fmt(x, spec: str = ".3g") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)
    return format(x, spec)


def time_step_fields(rep: dict, n_points: int) -> dict:
    """The assembled-operator time step of a quality report, for the tables (issue 21).

    ``dt_assembled`` (s) is 2 / sqrt(lambda_max) of the P1 operator (`stable_time_step`),
    ``nodes_per_dt`` the vertex count over it: an explicit solver's cost per simulated
    second is proportional to it (work per step ~ vertices, steps ~ 1 / dt).
    """
    ts = rep["time_step"]
    return {
        "points": int(n_points), "dt_assembled": ts["dt_assembled"], "dt_element": ts["dt_element"],
        "nodes_per_dt": n_points / ts["dt_assembled"], "mode_triangles": ts["mode_triangles"],
    }
