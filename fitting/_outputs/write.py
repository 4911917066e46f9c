"""Writing a fit: fit.json and one PNG per experiment, all or nothing."""

from __future__ import annotations

import json
import os
from pathlib import Path

from jaxdrum._internal import atomic_output_dir, save_figures


def write_fit(result, out_dir: str | os.PathLike, figures: bool = True) -> list[Path]:
    """Write ``fit.json`` (``FitResult.as_dict``) and, if ``figures``, ``<experiment>.png`` for each
    experiment into ``out_dir``. Everything is written into a temporary directory first and moved
    into place only when all of it succeeded, so an error leaves nothing behind."""
    with atomic_output_dir(out_dir) as tmp:
        with open(tmp / "fit.json", "w") as fh:
            json.dump(result.as_dict(), fh, indent=2)
        if figures:
            from .figures import fit_figures

            save_figures(fit_figures(result), tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return [Path(out_dir) / n for n in names]


def write_comparison(result, out_dir: str | os.PathLike, figures: bool = True) -> list[Path]:
    """Write a comparison of models (``ComparisonResult``), all or nothing:
    ``fit.json`` (``comparison`` and each pair's fit under ``fits``), ``comparison.csv`` and, if
    ``figures``, ``<azimuthal>+<axial>_<experiment>.png`` for each pair and experiment."""
    from .._comparison.comparison_table import comparison_csv

    with atomic_output_dir(out_dir) as tmp:
        with open(tmp / "fit.json", "w") as fh:
            json.dump(result.as_dict(), fh, indent=2)
        (tmp / "comparison.csv").write_text(comparison_csv(result))
        if figures:
            from .figures import fit_figures

            for lab, fit in zip(result.labels, result.fits):
                save_figures({f"{lab}_{name}": fig for name, fig in fit_figures(fit).items()}, tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return [Path(out_dir) / n for n in names]
