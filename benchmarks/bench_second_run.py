"""The command line run again: how much of a run is compilation, and how much a second
run on the same machine keeps of it (issue 18: "compile once per machine, not once per run").

Run: python -m benchmarks.bench_second_run [--model NAME] [--no-write]
Writes the "Second run of the command line" section.

Three fresh processes run the main job (``meshopt-jax run -o mesh.msh``) one after the
other on one empty cache folder (``MESHOPT_JAX_CACHE``): the first compiles and fills it,
the next two find it. A fourth process runs the same job twice with the cache off
(``MESHOPT_JAX_CACHE=""``); its second run reuses the solves compiled in memory, so its
stage 1 is the solve alone, the part of the time no cache can save. The times are the
command's own, from its plain progress lines (stage 1, snap and polish, finished), and the
process's wall time from outside (imports included).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._common import HERE, machine, write_section

TITLE = "Second run of the command line"
_LINES = {"stage1": r"^stage 1 .*?([0-9.]+) s$", "polish": r"^snap and polish .*?([0-9.]+) s$",
          "finished": r"^finished\s+([0-9.]+) s"}


def parse(stderr: str) -> dict[str, float]:
    """The seconds on the display's plain lines (NaN where a line is missing)."""
    out = {}
    for key, pattern in _LINES.items():
        m = re.search(pattern, stderr, re.MULTILINE)
        out[key] = float(m.group(1)) if m else float("nan")
    return out


def _command(model: str, folder: str, extra=()) -> list[str]:
    return [sys.executable, "-c", "import sys; from meshopt_jax._cli import main; sys.exit(main())",
            "run", model, "-o", str(Path(folder) / "mesh.msh"), *extra]


# The fourth run: the same model 3 % coarser, on the same cache. Its start has other
# array lengths; the command line's shape buckets (`SolveOptions.bucket`) let it find the
# solves compiled for the first (on model2 3 % finer does not: it crosses a bucket).
NEARBY = 1.03


def fresh_process(model: str, folder: str, cache: str, extra=()) -> dict:
    env = dict(os.environ, MESHOPT_JAX_CACHE=cache, PYTHONPATH=str(HERE.parent))
    t0 = time.perf_counter()
    proc = subprocess.run(_command(model, folder, extra), capture_output=True, text=True, env=env, cwd=HERE.parent)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"error": proc.stderr[-1000:]}
    return {"process": wall, **parse(proc.stderr)}


def in_process_twice(model: str, folder: str) -> list[dict]:
    """The main job twice in this process (cache off): the second reuses the compiled solves."""
    os.environ["MESHOPT_JAX_CACHE"] = ""
    from meshopt_jax._cli import main

    runs = []
    for _ in range(2):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["run", model, "-o", str(Path(folder) / "again.msh")])
        runs.append({"code": code, **parse(err.getvalue())})
    return runs


def run(model: str = "model2") -> tuple[str, dict]:
    with tempfile.TemporaryDirectory() as folder:
        cache = str(Path(folder) / "cache")
        cold, warm, warm2 = (fresh_process(model, folder, cache) for _ in range(3))
        from meshopt_jax import examples

        scaleref = NEARBY * examples.load(model).scaleref
        nearby = fresh_process(model, folder, cache, ["--scaleref", repr(scaleref)])
        env = dict(os.environ, PYTHONPATH=str(HERE.parent))
        proc = subprocess.run([sys.executable, "-m", "benchmarks.bench_second_run", "--worker", model, folder],
                              capture_output=True, text=True, env=env, cwd=HERE.parent)
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("[")]
        if proc.returncode != 0 or not lines:
            return f"the in-process runs failed: {proc.stderr[-1000:]}", {}
        same = json.loads(lines[-1])
    runs = {"first (empty cache)": cold, "second": warm, "third": warm2,
            f"fourth: another size (scaleref {scaleref:.2f} m, {100 * (NEARBY - 1):.0f} % coarser)": nearby}
    bad = [k for k, r in runs.items() if "error" in r]
    if bad:
        return f"{bad[0]} run failed: {runs[bad[0]]['error']}", {}
    solve = same[1]["stage1"]
    rows = ["| run | process wall (s) | finished (s) | stage 1 (s) | stage 1 less the solve (s) | snap and polish (s) |",
            "|---|---:|---:|---:|---:|---:|"]
    for name, r in runs.items():
        rows.append(f"| {name} | {r['process']:.1f} | {r['finished']:.1f} | {r['stage1']:.1f} | {r['stage1'] - solve:.1f} "
                    f"| {r['polish']:.1f} |")
    rows.append(f"| in one process, cache off: first | | {same[0]['finished']:.1f} | {same[0]['stage1']:.1f} | "
                f"{same[0]['stage1'] - solve:.1f} | {same[0]['polish']:.1f} |")
    rows.append(f"| in one process, cache off: second (the solves compiled) | | {same[1]['finished']:.1f} | {solve:.1f} | 0 "
                f"| {same[1]['polish']:.1f} |")
    ratio = (cold["stage1"] - solve) / max(warm["stage1"] - solve, 0.05)
    whole = (cold["finished"] - same[1]["finished"]) / max(warm["finished"] - same[1]["finished"], 0.05)
    body = (
        f"`python -m benchmarks.bench_second_run`; {machine()}.\n\n"
        f"`meshopt-jax run {model} -o mesh.msh` in three fresh processes one after the other on one empty "
        "cache folder (`MESHOPT_JAX_CACHE`), a fourth at another size on the same folder (the solves' arrays are "
        "padded to shape buckets, `SolveOptions.bucket`, so a nearby size can find the compiled solves; the "
        "stage-1 time less the solve says whether it did), then twice in one process with the cache off, where the second run "
        "reuses the solves compiled in memory: its stage 1 is the solve alone, what no cache can save. "
        "Times are the command's own (its progress lines; stage 1 as shown, the display rounds to 0.1 s), "
        "the process wall time from outside (imports included).\n\n" + "\n".join(rows) + "\n\n"
        f"Compilation in stage 1 (stage 1 less the solve): {cold['stage1'] - solve:.1f} s on the first run, "
        f"{warm['stage1'] - solve:.1f} s on the second: **{ratio:.1f}x** less. Over the whole run (finished, less the "
        f"run that compiled nothing): {whole:.1f}x less. Another size: {nearby['stage1'] - solve:.1f} s "
        "of stage 1 beside its solve.\n\n"
        "Target: the second run at least 3x faster in compilation than the first."
    )
    return body, {"runs": runs, "same_process": same, "ratio": ratio, "whole": whole}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default="model2")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--worker", nargs=2, metavar=("MODEL", "FOLDER"))
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(in_process_twice(*args.worker)))
        return
    body, _ = run(args.model)
    print(body)
    if not args.no_write:
        write_section(TITLE, body)


if __name__ == "__main__":
    main()
