"""The benchmarks: measurement scripts, the paper's reproduction and one-off studies.

A package so that the scripts share `benchmarks.lib` by import; run each as a module from
the repository root (``python -m benchmarks.<name>``), see ``benchmarks/README.md``.
"""
