"""Relighting a dataset: many faces under many lightings, on one machine or a
Ray cluster (``facerelight batch``; see ``docs/batch.md``).

- :class:`Manifest` and :func:`load_manifest`: what a batch draws
  (:mod:`facerelight.batch.manifest`).
- :func:`run_batch`: draws it into an output folder, resuming an earlier
  run there, and returns a :class:`BatchSummary` (:mod:`facerelight.batch.run`).
- OLAT bases: :func:`fibonacci_directions`, :func:`olat_weights`,
  :func:`olat_relight` (:mod:`facerelight.batch.olat`).
"""

from __future__ import annotations

from .manifest import Manifest, load_manifest
from .olat import OlatBasis, fibonacci_directions, load_olat_basis, olat_relight, olat_weights
from .run import BatchSummary, read_index, run_batch

__all__ = [
    "BatchSummary",
    "Manifest",
    "OlatBasis",
    "fibonacci_directions",
    "load_manifest",
    "load_olat_basis",
    "olat_relight",
    "olat_weights",
    "read_index",
    "run_batch",
]
