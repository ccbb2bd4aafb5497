"""What the benchmark scripts share: run metadata, worker processes, plotting, the
pretrained models, the measures and the model probes (one module each)."""

from pathlib import Path

#: The repository root: worker processes start here, so that ``benchmarks`` imports.
REPO = Path(__file__).resolve().parents[2]
#: Every script's JSON and PNG (the file names are the record; docs/results.md cites them).
RESULTS = REPO / "benchmarks" / "results"
