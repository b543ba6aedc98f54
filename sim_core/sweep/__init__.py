"""Parametric sweeps at scale: a YAML spec, a design of experiments, the variants run on
Dask (an embedded LocalCluster or an existing cluster), rows streamed to Parquet,
summary, global sensitivity (SALib) and plots. See docs/sweeps.md.

    spec.py      the spec file and its checks (errors name the line)
    design.py    grid, Monte Carlo, Sobol'/Saltelli, Morris: which variants run
    evaluate.py  run_variants(): the one place a variant is simulated; evaluate_chunk()
    models.py    driveline (the simulator) or ishigami (sensitivity check function)
    run.py       Dask: cluster, chunks, progress, worker loss, interruption
    store.py     the Parquet dataset of rows, resume
    report.py    summary table, Sobol'/Morris indices, plots
"""
from .spec import SpecError, SweepSpec, load_spec

__all__ = ["SpecError", "SweepSpec", "load_spec"]
