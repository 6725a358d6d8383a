"""Restitution error of the HIL loop: k in {1e5, 1e6, 1e7} N/m x delay in {1, 5, 10} ms x compensation,
with the energy observer only and with the passivity controller (hil.passivity)."""

from __future__ import annotations

METHODS = ("none", "prediction", "force_correction")
PASSIVITY = ("observer", "controller")


def run() -> dict:
    from sdhs.analysis.restitution import restitution_benchmark

    rows = []
    for k in (1e5, 1e6, 1e7):
        for d in (1.0, 5.0, 10.0):
            row = {"k": k, "delay_ms": d}
            for m in METHODS:
                for mode in PASSIVITY:
                    try:
                        r = restitution_benchmark(k, d, m, passivity=mode)
                    except RuntimeError:  # the bodies did not separate
                        row[f"{m}/{mode}"] = float("nan")
                        continue
                    row["e_ideal"] = r["restitution_ideal"]
                    row[f"{m}/{mode}"] = r["relative_error"]
            rows.append(row)
    return {"rows": rows}


def report(r: dict) -> str:
    lines = ["relative error of the restitution, HIL vs ideal (ideal platform + delay, 1 ms loop); "
             "observer / passivity controller",
             "| k (N/m) | delay (ms) | e ideal | none | prediction | force_correction |", "| --- | --- | --- | --- | --- | --- |"]
    for row in r["rows"]:
        lines.append(f"| {row['k']:.0e} | {row['delay_ms']:g} | {row['e_ideal']:.3f} | "
                     + " | ".join(" / ".join(f"{100 * row[m + '/' + p]:+.1f} %" for p in PASSIVITY) for m in METHODS) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
