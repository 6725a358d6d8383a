"""Run every benchmark in bench/ (bench_*.py with run() and report()) and print the results.

Each benchmark measures its references in the same run and prints ratios; the raw numbers
also go to bench/results.json (machine, date, numbers) for docs/performance.md.
"""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    only = set(argv)
    results = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, {platform.platform()}",
        "python": sys.version.split()[0],
    }
    print(f"# sdhs benchmarks, {results['date']}, {results['machine']}\n")
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem[len("bench_") :]
        if only and name not in only:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        r = mod.run()
        results[name] = r
        text = mod.report(r) if hasattr(mod, "report") else json.dumps(r, indent=2, default=str)
        print(f"## {name}  ({time.perf_counter() - t0:.0f} s)\n{text}\n", flush=True)
    out = HERE / "results.json"
    if only and out.exists():  # a subset updates its entries and keeps the others' last results
        kept = json.loads(out.read_text())
        for name in list(results):
            if name not in ("date", "machine", "python"):
                kept[name] = results[name]
                kept[f"{name}_date"] = results["date"]
        results = kept
    out.write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
