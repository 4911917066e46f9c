"""Writing a Sobol study: sobol.csv, sobol.json and the bar chart sobol.png, all or nothing."""

from __future__ import annotations

from .plot import figsize, plot_sobol
from .sobol import SobolResult


def write_sobol(result: SobolResult, out_dir, scene=None, figures: bool = True) -> list:
    """Write a study into ``out_dir``, all or nothing.

    Args:
        result: the study.
        out_dir: the output directory (replaced whole).
        scene: the ``Scene`` studied, written resolved at the top of sobol.json (default: none).
        figures: also write the bar chart sobol.png.

    Returns:
        The paths written: sobol.csv (one row per output and input), sobol.json and sobol.png.
    """
    import csv
    import json
    from pathlib import Path

    from .._outputs.results import atomic_output_dir
    from .._scene.scene import resolved_scene

    with atomic_output_dir(out_dir) as tmp:
        rows = result.rows()
        with open(tmp / "sobol.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
        content = result.to_dict()
        if scene is not None:
            content = {"scene": resolved_scene(scene), **content}
        with open(tmp / "sobol.json", "w") as fh:
            json.dump(content, fh, indent=2)
        if figures:
            from matplotlib.figure import Figure  # no pyplot: works under any backend

            fig = Figure(figsize=figsize(result))
            plot_sobol(result, fig.subplots(1, len(result.outputs), squeeze=False)[0])
            fig.savefig(tmp / "sobol.png", dpi=120)
        names = sorted(p.name for p in tmp.iterdir())
    return [Path(out_dir) / n for n in names]
