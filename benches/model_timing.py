"""Acquisition time of the bundled sample with specular_model phong and auto,
interleaved in one run (medians), for the cost of the model choice.

    python benches/model_timing.py [RUNS]
"""

from __future__ import annotations

import statistics
import sys

from facerelight.acquisition.pipeline import AcquireOptions, acquire_sample


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    times: dict[str, list[float]] = {"phong": [], "auto": []}
    fit: dict[str, list[float]] = {"phong": [], "auto": []}
    acquire_sample()  # warm caches
    for _ in range(runs):
        for name in times:
            a = acquire_sample(AcquireOptions(specular_model=name))
            times[name].append(a.timings["total"])
            fit[name].append(a.timings["fit"])
    for name in times:
        print(
            f"{name:<6} total {statistics.median(times[name]):.2f} s "
            f"(fit stage {statistics.median(fit[name]):.2f} s), runs {times[name]}"
        )


if __name__ == "__main__":
    main()
