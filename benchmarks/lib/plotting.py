"""Plotting boilerplate: every benchmark writes PNGs without a display."""

from __future__ import annotations


def pyplot():
    """matplotlib's pyplot on the Agg backend (imported late: the scripts' ``--help`` and
    their workers do not pay for matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, dpi: int = 110) -> None:
    """Lays out, writes and closes ``fig`` (a closed figure frees its memory in a loop)."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
