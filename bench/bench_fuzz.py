"""Every reader on thousands of seeded mutations of a well-formed file; JSON counts per reader.

Usage: python bench/bench_fuzz.py [WORK_DIR] [--cases N] [--readers NAME ...] [--jobs J]

The readers and the mutations are those of ``tests/fuzz_readers.py`` (the test suite runs 25 cases
of each). Each reader runs in a child process of its own, case after case, with warnings raised as
errors (as in the tests). Per case the outcome is one of: a result, a gaitfit error (what bad input
must give), another exception (a defect: the CLI would print "internal error"), or a crash (the child
died of a signal: a native crash in a library). After a crash the child is started again at the next
case, so one crash does not hide the rest. Target: 0 other exceptions, 0 crashes.

Output (stdout, JSON): per reader the counts, up to 5 examples of each failure kind (case number and
exception, to replay with the same seed), the seconds taken; and the totals.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
SHARED = Path(os.environ.get("GAITFIT_SHARED_DATA", REPO.parent / "shared" / "data"))


def _child(seeds: Path, name: str, start: int, stop: int, base_seed: int) -> None:
    """Run cases start..stop-1 of one reader, one JSON line per case on stdout (flushed)."""
    from fuzz_readers import readers, run_cases

    warnings.simplefilter("error")
    (reader,) = readers([name])
    with tempfile.TemporaryDirectory(prefix="gaitfit-fuzz-") as work:
        for i in range(start, stop):
            tally = run_cases(reader, seeds, Path(work), range(i, i + 1), base_seed)
            line = {"case": i, **{k: v for k, v in tally.as_dict().items() if k != "examples"}}
            if tally.examples:
                line["example"] = tally.examples[0]
            print(json.dumps(line), flush=True)


def _reader(seeds: Path, name: str, cases: int, base_seed: int) -> dict:
    """All cases of one reader in child processes; a child that dies is counted and restarted."""
    counts = {"result": 0, "gaitfit_error": 0, "other_exception": 0, "crash": 0}
    examples: dict[str, list] = {"other_exception": [], "crash": []}
    t0 = time.perf_counter()
    next_case = 0
    while next_case < cases:
        cmd = [sys.executable, __file__, "--child", name, "--seeds", str(seeds), "--start", str(next_case),
               "--stop", str(cases), "--base-seed", str(base_seed)]  # fmt: skip
        # stderr to a file: libraries print there (libpng: a line per damaged image) and a full pipe
        # would block the child
        err = tempfile.TemporaryFile(mode="w+")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        assert proc.stdout is not None
        for line in proc.stdout:
            row = json.loads(line)
            next_case = row["case"] + 1
            for k in ("result", "gaitfit_error", "other_exception"):
                counts[k] += row[k]
            if row.get("example") and len(examples["other_exception"]) < 5:
                examples["other_exception"].append(row["example"])
        rc = proc.wait()
        err.seek(0)
        stderr = err.read()
        err.close()
        if rc == 0 and next_case >= cases:
            break
        if rc < 0 or rc > 128:  # died of a signal while running case next_case
            counts["crash"] += 1
            if len(examples["crash"]) < 5:
                examples["crash"].append({"case": next_case, "signal": -rc if rc < 0 else rc - 128})
            next_case += 1
        else:
            raise RuntimeError(f"fuzz child for {name!r} failed (exit {rc}): {stderr[-2000:]}")
    return {"cases": cases, **counts, "examples": examples, "seconds": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path(tempfile.gettempdir()) / "gaitfit-bench-fuzz")
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--readers", nargs="*", default=None)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--base-seed", type=int, default=1)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--seeds", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--stop", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.seeds, args.child, args.start, args.stop, args.base_seed)
        return

    from fuzz_readers import build_seeds, readers

    seeds = args.work / "seeds"
    if not (seeds / "normative.json").exists():
        build_seeds(seeds, SHARED if SHARED.is_dir() else None)
    chosen = [r for r in readers(args.readers) if (seeds / r.seed).exists()]
    missing = sorted(r.name for r in readers(args.readers) if not (seeds / r.seed).exists())
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = dict(zip([r.name for r in chosen],
                           pool.map(lambda r: _reader(seeds, r.name, args.cases, args.base_seed), chosen),
                           strict=True))  # fmt: skip
    totals = {k: sum(r[k] for r in results.values()) for k in ("cases", "result", "gaitfit_error",
                                                                "other_exception", "crash")}  # fmt: skip
    out = {
        "bench": "fuzz",
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "jobs": args.jobs},
        "cases_per_reader": args.cases,
        "base_seed": args.base_seed,
        "readers": results,
        "skipped (seed not in the shared data)": missing,
        "totals": totals,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
