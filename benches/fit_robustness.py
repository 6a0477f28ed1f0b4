"""Section 4.2's robustness study on the bundled capture: the fit from N random starts.

The capture is acquired once (library defaults); its skin samples are then
fitted ``--starts`` times by :func:`facerelight.acquisition.fit.robustness_study`, each
fit from a start drawn uniformly in the parameter bounds, on ``--pixels``
evenly spread skin pixels. The starts the study actually used are recorded
(their spread over the bounds is part of the result: a study whose starts
were all alike would prove nothing), with every converged result, their
spread (std / |mean|, largest deviation from the mean) and the final loss.

Writes ``fit_robustness.json`` and ``fit_robustness.md`` under ``--out``.

    python benches/fit_robustness.py --starts 200 --out benches/results
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
from _results import RESULTS, machine, write
from numpy.typing import NDArray

import facerelight.acquisition.fit as fit_module
from facerelight.acquisition.fit import PARAMETER_NAMES, FitBounds, robustness_study
from facerelight.acquisition.pipeline import acquire_sample


class _RecordingRng:
    """Stands in for the study's generator inside ``fit_skin`` and keeps each start drawn."""

    def __init__(self, rng: np.random.Generator, starts: list[NDArray[np.float64]]) -> None:
        self._rng, self._starts = rng, starts

    def uniform(self, low: Any, high: Any, size: Any = None) -> NDArray[np.float64]:
        value = np.asarray(self._rng.uniform(low, high, size), dtype=np.float64)
        self._starts.append(value.copy())
        return value


def study_with_starts(
    samples: fit_module.FitSamples, shininess: float, **kwargs: Any
) -> tuple[dict[str, object], NDArray[np.float64]]:
    """``robustness_study(samples, shininess, **kwargs)`` and the (N, 5) starts it drew."""
    starts: list[NDArray[np.float64]] = []
    real = fit_module.fit_skin

    def recording(*args: Any, rng: np.random.Generator | None = None, **kw: Any) -> Any:
        assert rng is not None, "robustness_study fits from random starts"
        return real(*args, rng=_RecordingRng(rng, starts), **kw)  # type: ignore[arg-type]

    with mock.patch.object(fit_module, "fit_skin", recording):
        study = robustness_study(samples, shininess, **kwargs)
    return study, np.array(starts)


def run(args: argparse.Namespace) -> dict[str, Any]:
    a = acquire_sample()
    assert a.fit_samples is not None
    s = a.face.material.shininess
    t0 = time.perf_counter()
    study, starts = study_with_starts(
        a.fit_samples, s, n_starts=args.starts, seed=args.seed, max_pixels=args.pixels
    )
    seconds = time.perf_counter() - t0
    values = np.asarray(study.pop("values"))
    bounds = FitBounds()
    span = bounds.upper - bounds.lower
    start_range = starts.max(axis=0) - starts.min(axis=0)
    return {
        "what": "fit_skin from random starts on the bundled capture (section 4.2)",
        "command": f"python benches/fit_robustness.py --starts {args.starts} --seed {args.seed}"
        f" --pixels {args.pixels}",
        "meta": machine(),
        "shininess": s,
        "acquisition_fit": a.report["fit"],
        "seconds": seconds,
        "study": study,
        "bounds": {"lower": bounds.lower, "upper": bounds.upper},
        "starts_summary": {
            "min": dict(zip(PARAMETER_NAMES, starts.min(axis=0).tolist())),
            "max": dict(zip(PARAMETER_NAMES, starts.max(axis=0).tolist())),
            "range_over_bounds": dict(zip(PARAMETER_NAMES, (start_range / span).tolist())),
            "distinct": int(len(np.unique(starts, axis=0))),
        },
        "result_range_over_start_range": dict(
            zip(PARAMETER_NAMES, ((values.max(axis=0) - values.min(axis=0)) / start_range).tolist())
        ),
        "starts": starts,
        "values": values,
    }


def markdown(r: dict[str, Any]) -> str:
    st, ss = r["study"], r["starts_summary"]
    lines = [
        "# Fit robustness on the bundled capture (section 4.2)",
        "",
        f"`{r['command']}` — commit {r['meta']['commit']}, {r['meta']['date']}, "
        f"{r['meta']['cpus']} CPUs, {r['seconds']:.0f} s for the fits.",
        "",
        f"{st['n_starts']} starts drawn uniformly in the bounds ({ss['distinct']} distinct), "
        f"{st['pixels']} evenly spread skin pixels per fit, shininess {r['shininess']:.3f} "
        f"(estimated by the acquisition): {st['n_converged']} of {st['n_starts']} converged; "
        f"final RMS Luv loss {st['loss']['mean']:.4f} ± {st['loss']['std']:.2g}.",
        "",
        "| parameter | starts: min .. max | starts' range / bounds | result mean | rel. std % "
        "| max rel. deviation % | results' range / starts' range |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for name in PARAMETER_NAMES:
        lines.append(
            f"| {name} | {ss['min'][name]:.3f} .. {ss['max'][name]:.3f} "
            f"| {ss['range_over_bounds'][name]:.3f} | {st['mean'][name]:.5f} "
            f"| {st['rel_std_percent'][name]:.4f} | {st['max_rel_dev_percent'][name]:.4f} "
            f"| {r['result_range_over_start_range'][name]:.2e} |"
        )
    lines += ["", "The paper reports a relative standard deviation under 2.5 %."]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pixels", type=int, default=8192)
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args()
    r = run(args)
    path = write("fit_robustness", r, markdown(r), args.out)
    print(markdown(r))
    print(f"wrote {path} and {path.with_suffix('.md')}")


if __name__ == "__main__":
    main()
