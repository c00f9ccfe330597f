"""``umvic_report --out DIR``: the paper's section VI claims re-run in simulation, as a table
(report.md) with the figures beside it (umvic_ros/report/build.py)."""
