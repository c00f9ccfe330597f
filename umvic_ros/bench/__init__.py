"""Benchmarks that print figures (speed targets live here, not in timed tests).

``umvic_bench step``: per-controller step time on replayed closed-loop states (``step.py``).
Subcommands ``loop`` and ``lockstep`` are added by the nodes owners (``cli.SUBCOMMANDS``).
"""
