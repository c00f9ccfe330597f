"""Paper-style figures of a recorded run (matplotlib, Agg backend: headless).

``umvic_plot BAG --out DIR`` (:mod:`umvic_ros.plots.cli`) or :func:`plot_run`.
"""

from umvic_ros.plots.figures import FIGURES, plot_run

__all__ = ["FIGURES", "plot_run"]
