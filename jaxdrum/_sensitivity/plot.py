"""The bar chart of a Sobol study: S1 and ST with their bootstrap intervals, one panel per output."""

from __future__ import annotations

import numpy as np

from .options import OUTPUTS
from .sobol import SobolResult

_SCALE = {"m": (100.0, "cm"), "1/m": (1.0, "1/m"), "-": (1.0, "-")}


def figsize(result: SobolResult) -> tuple[float, float]:
    """The figure size (inches) of ``result``'s bar chart."""
    return (max(4.5, 0.9 * len(result.names) + 1.8) * len(result.outputs), 4.2)


def plot_sobol(result: SobolResult, axes=None):
    """Bar chart of S1 and ST (with bootstrap intervals) per input, one panel per output.

    Args:
        result: the study.
        axes: one matplotlib axes per output (default: a new pyplot figure).

    Returns:
        The axes, one per output.
    """
    if axes is None:
        import matplotlib.pyplot as plt

        axes = plt.subplots(1, len(result.outputs), figsize=figsize(result), squeeze=False)[1][0]
    x = np.arange(len(result.names))
    labels = [k.split(".")[-1] for k in result.names]
    for ax, o in zip(axes, result.outputs):
        ax.bar(x - 0.2, result.S1[o], 0.4, yerr=result.S1_conf[o], capsize=3, label="first order $S_1$")
        ax.bar(x + 0.2, result.ST[o], 0.4, yerr=result.ST_conf[o], capsize=3, label="total $S_T$")
        ax.set_xticks(x, labels, rotation=30, ha="right")
        ax.set_ylim(min(0.0, float(np.nanmin(result.S1[o] - result.S1_conf[o]))) - 0.02, 1.05)
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_ylabel("Sobol index (-)")
        unit = _SCALE.get(OUTPUTS.get(o, (None, "-"))[1], (1.0, "-"))
        ax.set_title(
            f"{o}: mean {result.mean[o] * unit[0]:.4g} {unit[1]}, sd {result.std[o] * unit[0]:.3g} {unit[1]}",
            fontsize=9,
        )
        ax.legend(fontsize=8)
    axes[0].figure.suptitle(
        f"Sobol indices ({result.n_samples} samples, {int(result.conf_level * 100)} % bootstrap intervals)", fontsize=10
    )
    axes[0].figure.tight_layout()
    return axes
